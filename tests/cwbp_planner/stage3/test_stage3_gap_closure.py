"""Gap closure (`stage3.gap_closure`): Gauss-Newton steps on a plan's own linearisation
close its dynamics gaps quadratically, as the independent check measures them, without
pushing a torque past its limit; `close_plan` keeps the closed plan only when the check
finds it closer to feasible."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cwbp_planner.stage3 import Stage3Result
from cwbp_planner.stage3 import gap_closure as gc
from cwbp_planner.stage3.csqp import build_shooting_problem
from cwbp_planner.stage3.feasibility import check_plan, cone_rows, cone_violation
from cwbp_planner.stage3.polish import violation
from cwbp_planner.stage3.tolerances import CONE_TOL


@pytest.fixture(scope="module")
def reference(flat, ctx):
    """The flat-ground problem and its IK reference states with quasi-static torques: a
    "plan" whose gaps are large (defect 0.4; the rollout of those torques diverges)."""
    problem = flat.problem(ctx, ik_collisions=False)
    ts = problem.knot_times(flat.CFG.dt)
    shooting = build_shooting_problem(ctx, flat.CFG, problem, ts)
    xs = [np.asarray(problem.state_reference(t)) for t in ts]
    xs[0] = np.asarray(problem.x0)
    us = np.asarray(shooting.quasiStatic(xs[:-1]))
    frames = sorted({c.frame for p in problem.phases for c in p.contacts})
    result = Stage3Result(
        t=ts,
        xs=np.asarray(xs),
        us=us,
        forces={f: np.zeros((len(us), 6)) for f in frames},
        phase_index=np.array([problem.phase_at(t) for t in ts]),
    )
    return problem, result


@pytest.fixture(scope="module")
def exact(ctx, flat, reference):
    """A plan with exact dynamics: the reference, its gaps closed to round-off."""
    problem, result = reference
    return problem, gc.close_gaps(ctx, flat.CFG, problem, result, steps=6, floor=0.0)


def perturbed(result: Stage3Result, scale: float = 1e-4, seed: int = 0) -> Stage3Result:
    """``result`` with its torques moved by up to ``scale`` [N m] and its states kept:
    gaps of order dt M⁻¹ scale at every knot."""
    rng = np.random.default_rng(seed)
    us = result.us + rng.uniform(-scale, scale, result.us.shape)
    return dataclasses.replace(result, us=us)


def check(ctx, flat, problem, result: Stage3Result):
    """The independent check of ``result``."""
    cfg = flat.CFG
    return check_plan(
        ctx, problem, result.t, result.xs, result.us, gains=cfg.contact_gains, dt=cfg.dt
    )


def defect(ctx, flat, problem, result: Stage3Result) -> float:
    """The independent check's dynamics defect of ``result``."""
    return check(ctx, flat, problem, result).dynamics_defect


def test_large_gaps_close_too(flat, ctx, reference, exact) -> None:
    problem, result = reference
    assert defect(ctx, flat, problem, result) > 0.1
    _, closed = exact
    assert defect(ctx, flat, problem, closed) < 1e-11


def test_gaps_close_quadratically_as_the_check_measures_them(flat, ctx, exact) -> None:
    problem, result = exact
    start = perturbed(result)
    d0 = defect(ctx, flat, problem, start)
    assert 1e-4 < d0 < 1e-1  # a near-miss, as the passes leave them
    one = gc.close_gaps(ctx, flat.CFG, problem, start, steps=1)
    d1 = defect(ctx, flat, problem, one)
    two = gc.close_gaps(ctx, flat.CFG, problem, start, steps=2)
    d2 = defect(ctx, flat, problem, two)
    # Newton-like: each step takes the gap to (a constant times) its square.
    assert d1 < 10.0 * d0**2 and d1 < 1e-2 * d0
    assert d2 < max(10.0 * d1**2, 1e-10)
    # The solver's gaps and the check's defect are the same quantity.
    assert one.passes["gap_closure"].iterations == 1
    assert one.passes["gap_closure"].gap_norm == pytest.approx(d1, rel=1e-3, abs=1e-11)
    # The correction goes into the torques: states move far less than the torques do.
    dq = np.abs(two.xs - start.xs).max()
    du = np.abs(two.us - start.us).max()
    print(f"defects {d0:.2e} {d1:.2e} {d2:.2e}; |dq| {dq:.2e}, |du| {du:.2e}")
    assert dq < 0.1 * du and du < 2e-4


def test_torques_at_their_limits_stay_within_them(flat, ctx, exact, monkeypatch) -> None:
    problem, result = exact
    # Limits where the plan's torques peak: each joint sits on its limit at one knot.
    limit = np.abs(result.us).max(axis=0)
    monkeypatch.setattr(type(ctx), "effort", property(lambda self: limit))
    start = perturbed(result)
    start = dataclasses.replace(start, us=np.clip(start.us, -limit, limit))
    on_limit = np.isclose(np.abs(start.us), limit, rtol=0.0, atol=1e-12)
    assert on_limit.sum() >= 10
    d0 = defect(ctx, flat, problem, start)
    closed = gc.close_gaps(ctx, flat.CFG, problem, start)
    assert np.all(np.abs(closed.us) <= limit + 1e-12)
    # The torques on their limits stay there (within 1e-6 N m: the correction goes
    # elsewhere).
    held = limit[np.nonzero(on_limit)[1]]
    np.testing.assert_allclose(np.abs(closed.us[on_limit]), held, rtol=0.0, atol=1e-6)
    assert defect(ctx, flat, problem, closed) < 1e-3 * d0


def test_joints_past_their_limits_are_pulled_inside(flat, ctx, exact) -> None:
    """A joint the plan takes 2e-3 rad past its (lowered) upper limit ends within it and
    the gaps closed."""
    problem, result = exact
    model = ctx.model
    qj = result.xs[:, 7 : model.nq]
    # The joint that moves most over the plan, its peak away from the fixed first knot.
    j = int(np.argmax(qj.max(axis=0) - qj.min(axis=0)))
    limit = qj[:, j].max() - 2e-3
    assert qj[0, j] < limit - 1e-3
    upper = model.upperPositionLimit.copy()
    try:
        lowered = upper.copy()
        lowered[7 + j] = limit
        model.upperPositionLimit = lowered
        before = check(ctx, flat, problem, result)
        assert before.joint_position_violation == pytest.approx(2e-3, rel=1e-6)
        closed = gc.close_gaps(ctx, flat.CFG, problem, result)
        after = check(ctx, flat, problem, closed)
    finally:
        model.upperPositionLimit = upper
    assert after.joint_position_violation == 0.0
    assert after.dynamics_defect < 1e-6  # the limit's pull is a step of its own
    assert closed.xs[1:, 7 + j].max() <= limit - 0.5 * gc.STATE_LIMIT_MARGIN
    # The feet hold the ground, so the legs move together; nothing moves by more than
    # about the excursion it corrects.
    moved = np.abs(closed.xs[:, 7 : model.nq] - qj)
    print(f"joint {j}: moved {moved[:, j].max():.2e} rad, all joints {moved.max():.2e}")
    assert moved.max() < 3e-3


def with_friction(problem, scale: float):
    """``problem`` with every contact's friction coefficient times ``scale``."""
    phases = tuple(
        dataclasses.replace(
            p, contacts=tuple(dataclasses.replace(c, mu=c.mu * scale) for c in p.contacts)
        )
        for p in problem.phases
    )
    return dataclasses.replace(problem, phases=phases)


def test_forces_outside_their_cones_are_pulled_inside(flat, ctx, exact) -> None:
    """With friction lowered until the plan's forces leave their Coulomb cones by 1-3 N
    (the check's tolerance is 0.5 N), the closure brings every cone row within the
    tolerance and keeps the gaps closed and the torques within their limits."""
    problem, result = exact
    lo, hi = 0.0, 1.0  # bisect the friction scale for a 1-3 N violation
    for _ in range(30):
        scale = 0.5 * (lo + hi)
        low = with_friction(problem, scale)
        before = check(ctx, flat, low, result)
        if 1.0 <= before.cone_violation <= 3.0:
            break
        lo, hi = (lo, scale) if before.cone_violation < 1.0 else (scale, hi)
    assert 1.0 <= before.cone_violation <= 3.0, before.cone_violation
    closed = gc.close_gaps(ctx, flat.CFG, low, result)
    after = check(ctx, flat, low, closed)
    print(f"friction x{scale}: cone {before.cone_violation:.2f} -> {after.cone_violation:.3f} N")
    assert after.cone_violation <= CONE_TOL
    assert after.dynamics_defect < 1e-5
    assert np.all(np.abs(closed.us) <= np.asarray(ctx.effort) + 1e-12)
    rows = cone_rows(np.r_[3.0, 4.0, 10.0, 0.0, 0.0, 0.0], np.eye(3), 0.25, foot=False)
    assert [v for _, v in rows] == pytest.approx([-10.0, 2.5])  # −f_n, ‖f_t‖ − μ f_n
    np.testing.assert_allclose(rows[1][0][:3], [0.6, 0.8, -0.25])
    assert cone_violation(np.r_[3.0, 4.0, 10.0, 0.0, 0.0, 0.0], np.eye(3), 0.25, foot=False) == 2.5


def test_riccati_step_solves_the_equality_constrained_qp() -> None:
    """The LQR step with extra stage costs (a limit target, a cone row's cross terms)
    equals the dense KKT solution of the same QP on a small random problem."""
    rng = np.random.default_rng(3)
    n, ndx, nu = 4, 3, 2
    fx = [np.eye(ndx) + 0.1 * rng.standard_normal((ndx, ndx)) for _ in range(n)]
    fu = [rng.standard_normal((ndx, nu)) for _ in range(n)]
    gaps = [rng.standard_normal(ndx) for _ in range(n + 1)]
    effort = np.full(nu, 10.0)
    us = [np.zeros(nu) for _ in range(n)]
    us[1][0] = effort[0]  # on its limit: weighted LIMIT_WEIGHT
    costs = {k: gc._StageCost(ndx, nu) for k in (1, 2, n)}
    costs[2].add_row(rng.standard_normal(ndx), rng.standard_normal(nu), 0.7, 5.0)
    costs[1].l_xx[0, 0] += 50.0
    costs[1].l_x[0] -= 50.0 * 0.2
    costs[n].l_x += rng.standard_normal(ndx)
    dxs, dus = gc._min_norm_step(fx, fu, gaps, us, effort, costs)

    # Dense: z = (δx_0..δx_n, δu_0..δu_{n-1}), min ½ zᵀ H z + hᵀ z s.t. C z = c.
    nx = (n + 1) * ndx
    nz = nx + n * nu
    h_mat, h_vec = np.zeros((nz, nz)), np.zeros(nz)
    for k in range(n + 1):
        c = costs.get(k, gc._StageCost(ndx, nu))
        xs_ = slice(k * ndx, (k + 1) * ndx)
        h_mat[xs_, xs_] += c.l_xx
        h_vec[xs_] += c.l_x
        if k < n:
            u_ = slice(nx + k * nu, nx + (k + 1) * nu)
            r = np.where(np.abs(us[k]) >= effort - gc.LIMIT_BAND, gc.LIMIT_WEIGHT, gc.TORQUE_WEIGHT)
            h_mat[u_, u_] += np.diag(r) + c.l_uu
            h_mat[u_, xs_] += c.l_ux
            h_mat[xs_, u_] += c.l_ux.T
            h_vec[u_] += c.l_u
    rows, rhs = [], []
    first = np.zeros((ndx, nz))
    first[:, :ndx] = np.eye(ndx)
    rows.append(first)
    rhs.append(gaps[0])
    for k in range(n):
        row = np.zeros((ndx, nz))
        row[:, (k + 1) * ndx : (k + 2) * ndx] = np.eye(ndx)
        row[:, k * ndx : (k + 1) * ndx] = -fx[k]
        row[:, nx + k * nu : nx + (k + 1) * nu] = -fu[k]
        rows.append(row)
        rhs.append(gaps[k + 1])
    c_mat, c_vec = np.vstack(rows), np.concatenate(rhs)
    kkt = np.block([[h_mat, c_mat.T], [c_mat, np.zeros((len(c_vec), len(c_vec)))]])
    z = np.linalg.solve(kkt, np.concatenate([-h_vec, c_vec]))[:nz]
    np.testing.assert_allclose(np.concatenate(dxs), z[:nx], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(np.concatenate(dus), z[nx:], rtol=1e-8, atol=1e-9)


def test_a_plan_without_gaps_is_left_as_it_is(flat, ctx, exact) -> None:
    problem, result = exact
    closed = gc.close_gaps(ctx, flat.CFG, problem, result)
    assert closed.passes["gap_closure"].iterations == 0
    np.testing.assert_array_equal(closed.xs, result.xs)
    np.testing.assert_array_equal(closed.us, result.us)


def test_close_plan_keeps_the_better_of_the_two(flat, ctx, exact, monkeypatch) -> None:
    problem, result = exact
    start = perturbed(result)
    report = check(ctx, flat, problem, start)
    assert not report.feasible

    closed, closed_report = gc.close_plan(ctx, problem, flat.CFG, start, report)
    assert violation(closed_report) < violation(report)
    assert not closed.passes["gap_closure"].rejected
    assert np.abs(closed.us - start.us).max() > 0.0

    # A check that finds the closed plan worse: the plan is kept as it was.
    worse = dataclasses.replace(report, dynamics_defect=10.0 * report.dynamics_defect)
    monkeypatch.setattr(gc, "check_result", lambda *a, **k: worse)
    kept, kept_report = gc.close_plan(ctx, problem, flat.CFG, start, report)
    assert kept_report is report
    np.testing.assert_array_equal(kept.us, start.us)
    assert kept.passes["gap_closure"].rejected

    # A feasible plan is not touched.
    ok = dataclasses.replace(report, feasible=True, reason="")
    same, same_report = gc.close_plan(ctx, problem, flat.CFG, start, ok)
    assert same is start and same_report is ok
