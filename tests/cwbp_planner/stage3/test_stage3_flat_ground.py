"""Stage 3 on flat ground: a two-phase plan (double support, then the right foot lifts),
checked independently; collision residual Jacobians; pass 2 against pass 1."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
crocoddyl = pytest.importorskip("crocoddyl")
pytest.importorskip("mim_solvers")

from cwbp_gym.robot import g1  # noqa: E402
from cwbp_planner.stage3 import (  # noqa: E402
    solve_stage3,
)
from cwbp_planner.stage3.collision_residual import ResidualModelCollisionDistances  # noqa: E402
from cwbp_planner.stage3.feasibility import CONE_TOL, PENETRATION_TOL, check_plan  # noqa: E402
from cwbp_planner.stage3.tolerances import DEFECT_TOL  # noqa: E402


@pytest.mark.parametrize("friction", ["hard", "barrier"])
def test_two_phase_plan_passes_independent_feasibility_check(ctx, friction, flat):
    problem = flat.problem(ctx)
    cfg = dataclasses.replace(flat.CFG, friction=friction)
    result = solve_stage3(problem, cfg, ctx)
    pass1 = result.passes["pass1"]
    # Converged, or stopped on a stalled cost with its gaps closed and limits met.
    assert pass1.converged or (pass1.gap_norm < 1e-6 and pass1.constraint_norm < 1e-6)
    report = check_plan(
        ctx, problem, result.t, result.xs, result.us, gains=cfg.contact_gains, dt=cfg.dt
    )
    assert report.feasible, report.reason
    assert report.torque_violation <= 1e-3 and report.cone_violation <= CONE_TOL
    # The stance feet stay where they stand (a position gain and a landing bound).
    assert report.contact_offset < 0.01
    # The independent dynamics gives the solver's contact forces.
    for frame, wrench in report.forces.items():
        np.testing.assert_allclose(wrench, result.forces[frame], atol=1e-2)
    # Physics: the right foot carries nothing once lifted, and rises to the guide height.
    lifted = result.t[:-1] > flat.SWING
    assert np.abs(result.forces["right_foot"][lifted]).max() == 0.0
    data = ctx.model.createData()
    heights = []
    for x in result.xs:
        pin.framesForwardKinematics(ctx.model, data, x[: ctx.model.nq])
        heights.append(data.oMf[ctx.model.getFrameId("right_foot")].translation[2])
    assert max(heights) == pytest.approx(flat.LIFT, abs=0.02)
    # Weight is carried: mean vertical force over double support equals m g within 5 %.
    ds = ~lifted
    fz = result.forces["left_foot"][ds, 2] + result.forces["right_foot"][ds, 2]
    assert fz.mean() == pytest.approx(g1.TOTAL_MASS_29DOF * 9.81, rel=0.05)


def test_collision_residual_jacobian_matches_finite_differences(ctx):
    m = ctx.model
    residual = ResidualModelCollisionDistances(ctx.state, 27, ctx.geometry, ctx.self_pairs)

    def evaluate(q):
        data = m.createData()
        rdata = residual.createData(crocoddyl.DataCollectorMultibody(data))
        pin.forwardKinematics(m, data, q)
        pin.computeJointJacobians(m, data, q)
        x = np.concatenate([q, np.zeros(m.nv)])
        residual.calc(rdata, x)
        residual.calcDiff(rdata, x)
        return rdata.r.copy(), rdata.Rx[:, : m.nv].copy()

    rng = np.random.default_rng(3)
    for _ in range(3):
        q = pin.randomConfiguration(m)
        q[:3] = rng.uniform(-1, 1, 3)
        r, jac = evaluate(q)
        assert np.isfinite(r).all()
        eps, fd = 1e-6, np.zeros_like(jac)
        for i in range(m.nv):
            dq = np.zeros(m.nv)
            dq[i] = eps
            fd[:, i] = (
                evaluate(pin.integrate(m, q, dq))[0] - evaluate(pin.integrate(m, q, -dq))[0]
            ) / (2 * eps)
        np.testing.assert_allclose(jac, fd, atol=1e-6)


@pytest.fixture(scope="module")
def colliding(ctx, flat):
    """The right palm's guide into the torso, a reference that follows it there, and its
    pass 1 alone (hard cones, no collision constraints): (problem, config, result), one
    solve shared by the pass-2 tests."""
    # 9 cm: pass 1, converged on the reference, leaves the palm 2.8 cm deep (6 cm leave
    # 0.7 cm; 10 cm leave 3.6 cm, of which the active-set round pulls out only 0.3 cm).
    problem = flat.problem(ctx, palm_shift=0.09, ik_collisions=False)
    cfg = dataclasses.replace(flat.CFG, friction="hard")
    return problem, cfg, solve_stage3(problem, cfg, ctx)


def test_only_pass1_stops_before_the_collision_pass(ctx, colliding):
    """With collisions on, ``only_pass1`` returns pass 1's plan: the same as a solve with
    the collision pass off, still 2.8 cm into the torso (what bench_pass1 measures)."""
    problem, cfg1, pass1 = colliding
    cfg = dataclasses.replace(cfg1, self_collision=True)
    alone = solve_stage3(problem, cfg, ctx, only_pass1=True)
    assert set(alone.passes) == {"pass1"}
    np.testing.assert_allclose(alone.xs, pass1.xs, atol=1e-9)
    report = check_plan(
        ctx, problem, alone.t, alone.xs, alone.us, gains=cfg.contact_gains, dt=cfg.dt
    )
    assert report.max_penetration > PENETRATION_TOL


@pytest.mark.slow
def test_pass_two_reduces_penetration_of_pass_one(ctx, colliding):
    problem, cfg1, pass1 = colliding
    before = check_plan(
        ctx, problem, pass1.t, pass1.xs, pass1.us, gains=cfg1.contact_gains, dt=cfg1.dt
    )
    assert before.max_penetration > 0.02  # the case collides without pass 2
    # 80 iterations, as the active-set test: with 15 the palm, drawn into the torso by its
    # guide and the reference alike, comes out only from 2.8 to 2.7 cm.
    cfg2 = dataclasses.replace(cfg1, self_collision=True, max_iter_pass2=80)
    both = solve_stage3(problem, cfg2, ctx)
    kept = [s for n, s in both.passes.items() if n.startswith("pass2") and not s.rejected]
    assert kept and kept[0].collision_constraints > 0
    after = check_plan(ctx, problem, both.t, both.xs, both.us, gains=cfg2.contact_gains, dt=cfg2.dt)
    # Within the check's tolerance (pass 2 stops at the first plan the check accepts).
    assert after.max_penetration <= PENETRATION_TOL < before.max_penetration


def test_polish_makes_a_stopped_early_plan_feasible(ctx, flat):
    from cwbp_planner.stage3.polish import check_result, polish_stage3, violation

    problem = flat.problem(ctx)
    cfg = dataclasses.replace(flat.CFG, max_iter_pass1=3, max_qp_iters=50, eps_abs=1e-3)
    early = solve_stage3(problem, cfg, ctx)
    before = check_result(ctx, problem, early, cfg)
    # Stopped well short of converged (from the contact-projected reference, 3 CSQP
    # iterations leave a defect of about 5x the check's tolerance).
    assert not before.feasible and before.dynamics_defect > 3 * DEFECT_TOL
    polished = polish_stage3(problem, cfg, ctx, early)
    after = check_result(ctx, problem, polished, cfg)
    assert after.feasible, after.reason
    assert violation(after) < violation(before)
    assert set(polished.passes) == {"pass1", "polish"} and polished.passes["polish"].iterations
    assert polished.forces.keys() == early.forces.keys()


def test_one_pair_collision_residual_fills_its_jacobian(ctx):
    """eigenpy hands a (1, ndx) Rx over as a 1-D array: one pair must still write its row
    (it raised IndexError inside CSQP, which aborts the process)."""
    m = ctx.model
    q = pin.neutral(m)
    q[7:] = g1.standing_joint_positions()
    x = np.concatenate([q, np.zeros(m.nv)])
    rows = []
    for ids in (ctx.self_pairs[:1], ctx.self_pairs[:3]):
        residual = ResidualModelCollisionDistances(ctx.state, 27, ctx.geometry, ids)
        pdata = m.createData()
        pin.forwardKinematics(m, pdata, q)
        pin.computeJointJacobians(m, pdata, q)
        data = residual.createData(crocoddyl.DataCollectorMultibody(pdata))
        residual.calc(data, x)
        residual.calcDiff(data, x)
        rows.append(np.atleast_2d(np.array(data.Rx)))
    assert rows[0].shape == (1, m.nv * 2)
    assert np.abs(rows[0][0]).max() > 0
    np.testing.assert_allclose(rows[0][0], rows[1][0], atol=1e-12)


def test_active_set_round_adds_the_pairs_pass_two_missed(ctx, colliding):
    """A pass 2 that left a colliding pair unconstrained (here: none constrained, the
    palm in the torso) is solved again from pass 1 with the pairs near its plan."""
    from cwbp_planner.stage3.collision_pass import active_collision_pairs, active_set_round
    from cwbp_planner.stage3.csqp import PassStats, pass2_config

    problem, cfg1, pass1 = colliding
    # 80 iterations: the reference follows the palm into the torso here (no IK collisions),
    # and from it 40 pull the palm out only to 2.6 cm.
    cfg = dataclasses.replace(cfg1, self_collision=True, max_iter_pass2=80)
    cfg2 = pass2_config(cfg)
    before = check_plan(
        ctx, problem, pass1.t, pass1.xs, pass1.us, gains=cfg.contact_gains, dt=cfg.dt
    )
    assert before.max_penetration > 0.02
    ts, start = pass1.t, (list(pass1.xs), list(pass1.us))
    blind = PassStats(gap_norm=1e-6, constraint_norm=1e-6)  # consistent, nothing constrained
    passes: dict[str, PassStats] = {}
    out = active_set_round(
        ctx, cfg, cfg2, problem, ts, start, blind, pass1.xs, [[] for _ in ts], 1, passes, 1
    )
    assert out is not None and blind.rejected and not passes["pass2_active_set"].rejected
    st, xs, us, active = out
    assert active == active_collision_pairs(ctx, cfg, problem, ts, pass1.xs)
    after = check_plan(
        ctx, problem, ts, np.asarray(xs), np.asarray(us), gains=cfg.contact_gains, dt=cfg.dt
    )
    # Pulled out to within the check's tolerance (2.8 cm deep before).
    assert after.max_penetration <= PENETRATION_TOL < before.max_penetration
    assert after.dynamics_defect < 1e-2
    # Nothing missed any more: no second round.
    again = active_set_round(ctx, cfg, cfg2, problem, ts, start, st, xs, active, 1, {}, 2)
    assert again is None


def test_pass_one_replaces_a_gappy_pass_two_only_when_it_collides(ctx, flat, colliding):
    """A pass 2 left far from consistent falls back to pass 1 unless it is collision-free
    (the polish closes gaps, not penetrations); a consistent one is always kept."""
    from cwbp_planner.stage3.collision_pass import falls_back_to_pass1
    from cwbp_planner.stage3.csqp import PassStats

    into_torso, off, into_torso_pass1 = colliding
    cfg = dataclasses.replace(off, self_collision=True)
    free = flat.problem(ctx)
    for problem, collides in ((into_torso, True), (free, False)):
        plan = into_torso_pass1 if collides else solve_stage3(problem, off, ctx)
        depth = check_plan(
            ctx, problem, plan.t, plan.xs, plan.us, gains=cfg.contact_gains, dt=cfg.dt
        ).max_penetration
        assert (depth > 0.025) == collides
        none = [[] for _ in plan.t]  # the pairs near its own plan are found anyway
        gappy, consistent = PassStats(gap_norm=50.0), PassStats(gap_norm=1e-4)
        args = (ctx, cfg, problem, plan.t)
        assert falls_back_to_pass1(*args, gappy, 1e-6, plan.xs, none) == collides
        assert not falls_back_to_pass1(*args, consistent, 1e-6, plan.xs, none)
        assert not falls_back_to_pass1(*args, gappy, 1.0, plan.xs, none)  # gaps within 100x


@pytest.mark.parametrize("solver", ["fddp", "csqp", "fddp-csqp"])
def test_pass_one_solver_is_a_choice_and_each_gives_a_feasible_plan(ctx, flat, solver):
    """Pass 1 with FDDP (constraints as barriers), CSQP (hard) or FDDP then CSQP, then
    the collision pass with the feasibility stop: every plan passes the independent
    check."""
    problem = flat.problem(ctx, palm_shift=0.11)
    cfg = dataclasses.replace(
        flat.CFG, pass1_solver=solver, self_collision=True, feasibility_check_every=5
    )
    result = solve_stage3(problem, cfg, ctx)
    assert result.passes["pass1"].iterations > 0
    assert result.passes["pass1"].gap_norm < 1e-2
    kept = [s for n, s in result.passes.items() if n != "pass1" and not s.rejected]
    report = check_plan(
        ctx, problem, result.t, result.xs, result.us, gains=cfg.contact_gains, dt=cfg.dt
    )
    assert report.feasible, report.reason
    assert kept and kept[-1].stopped_feasible


def test_pass_one_with_collisions_keeps_the_reference_pairs_and_may_end_the_plan(ctx, flat):
    """With ``pass1_collisions`` pass 1 constrains the pairs near the (collision-free) IK
    reference: the palm dragged into the torso stays out of it, and a pass 1 the
    independent check accepts is the plan (no pass 2)."""
    problem = flat.problem(ctx, palm_shift=0.11)
    cfg = dataclasses.replace(
        flat.CFG, self_collision=True, pass1_collisions=True, feasibility_check_every=5
    )
    result = solve_stage3(problem, cfg, ctx)
    pass1 = result.passes["pass1"]
    assert pass1.collision_constraints > 0
    report = check_plan(
        ctx, problem, result.t, result.xs, result.us, gains=cfg.contact_gains, dt=cfg.dt
    )
    assert report.feasible, report.reason
    assert report.max_penetration <= PENETRATION_TOL
    assert pass1.stopped_feasible and set(result.passes) == {"pass1"}


def test_a_runaway_filter_pass1_is_solved_again_under_the_merit_line_search(ctx, flat):
    """Pass 1 under the filter that trips the divergence test (here at once: a ratio far
    below 1) is kept as ``pass1_filter``, rejected and flagged, and pass 1 is solved again
    from the same start under the merit line search: that plan passes the check."""
    problem = flat.problem(ctx)
    cfg = dataclasses.replace(flat.CFG, line_search="filter", pass1_divergence=1e-9)
    result = solve_stage3(problem, cfg, ctx)
    runaway, kept = result.passes["pass1_filter"], result.passes["pass1"]
    assert runaway.diverged and runaway.rejected and runaway.iterations == 2
    assert not kept.diverged and not kept.rejected and kept.iterations > 2
    report = check_plan(
        ctx, problem, result.t, result.xs, result.us, gains=cfg.contact_gains, dt=cfg.dt
    )
    assert report.feasible, report.reason


def test_knot_forces_are_the_pass1_problems(ctx, flat):
    """The plan's contact forces come from knot models built one at a time (so pass 1's
    problem need not outlive pass 1): the same wrenches as the whole problem gives, and
    the quasi-static seed's carry the robot's weight."""
    from cwbp_planner.stage3.csqp import contact_forces, knot_forces

    problem = flat.problem(ctx)
    shooting, _, xs0, us0 = flat.seeded_solver(ctx, problem, flat.CFG)
    ts = problem.knot_times(flat.CFG.dt)
    frames = ["left_foot", "right_foot"]
    whole = contact_forces(ctx, shooting, xs0, us0, frames)
    one_by_one = knot_forces(ctx, flat.CFG, problem, ts, xs0, us0, frames)
    for frame in frames:
        np.testing.assert_array_equal(one_by_one[frame], whole[frame])
    fz = one_by_one["left_foot"][0, 2] + one_by_one["right_foot"][0, 2]
    assert fz == pytest.approx(g1.TOTAL_MASS_29DOF * 9.81, rel=0.05)
