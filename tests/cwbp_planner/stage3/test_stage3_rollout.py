"""`rollout`: the closed-loop rollout of a CSQP iterate that still has dynamics gaps, and
the feasibility stop test that accepts it or, first, the iterate's gap closure."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cwbp_planner.stage3.collision_pass import feasible_test
from cwbp_planner.stage3.csqp import PassStats, build_shooting_problem, make_solver, run_csqp
from cwbp_planner.stage3.feasibility import check_plan
from cwbp_planner.stage3.rollout import closed_loop_rollout, feedback_gains
from cwbp_planner.stage3.seed import balanced_controls
from cwbp_planner.stage3.tolerances import DEFECT_TOL

#: The most CSQP iterations spent looking for an iterate that fails on its defect alone.
MAX_ITERATIONS = 40


@pytest.fixture(scope="module")
def gappy(ctx, flat):
    """The flat-ground problem, its knot times, shooting problem and a CSQP solver at the
    first iterate whose only failure under the independent check is its dynamics defect,
    with CSQP's gaps within ``rollout_gap`` (7.7e-3 after 11 iterations): the case the
    rollout is for."""
    problem = flat.problem(ctx)
    cfg = dataclasses.replace(flat.CFG, early_stop_every=0)
    ts = problem.knot_times(cfg.dt)
    xs = [np.asarray(problem.state_reference(t), dtype=float) for t in ts]
    xs[0] = np.asarray(problem.x0, dtype=float)
    us, _ = balanced_controls(ctx, problem, ts, xs, cfg.dt, friction_facets=cfg.friction_facets)
    shooting = build_shooting_problem(ctx, cfg, problem, ts)
    solver = make_solver(shooting, cfg)
    for _ in range(MAX_ITERATIONS):
        run_csqp(solver, xs, us, 1, PassStats(), cfg, early_stop=False)
        xs, us = solver.xs, solver.us
        report = check_plan(
            ctx, problem, ts, np.asarray(xs), np.asarray(us), gains=cfg.contact_gains, dt=cfg.dt
        )
        gap = max(float(np.abs(f).max()) for f in solver.fs)  # what the stop test gates on
        alone = report.reason.startswith("dynamics defect") and ";" not in report.reason
        if alone and gap <= cfg.rollout_gap:
            return problem, cfg, ts, shooting, solver
    pytest.fail(f"no iterate failed on its defect alone in {MAX_ITERATIONS} iterations")


def checked(ctx, problem, ts, cfg, xs, us):
    """The independent check of ``(xs, us)``."""
    return check_plan(
        ctx, problem, ts, np.asarray(xs), np.asarray(us), gains=cfg.contact_gains, dt=cfg.dt
    )


def deviation(ctx, xs, ys) -> float:
    """Largest |x ⊖ y| over knots and tangent coordinates."""
    return max(float(np.abs(ctx.state.diff(x, y)).max()) for x, y in zip(xs, ys, strict=True))


def test_rollout_has_no_gaps_and_stays_within_the_iterates_gaps(ctx, gappy):
    """The rollout's dynamics defect under the independent check is round-off, its
    deviation from the iterate is of the order of the iterate's own defect, and CSQP's
    feedback gains and DDP's give the same trajectory."""
    problem, cfg, ts, shooting, solver = gappy
    contact = cfg.contact_gains
    iterate = check_plan(
        ctx, problem, ts, np.asarray(solver.xs), np.asarray(solver.us), gains=contact, dt=cfg.dt
    )
    assert DEFECT_TOL < iterate.dynamics_defect < cfg.rollout_gap  # the case the rollout is for
    xs, us = closed_loop_rollout(
        ctx, shooting.runningModels, shooting.x0, solver.xs, solver.us, solver.K
    )
    report = check_plan(ctx, problem, ts, xs, us, gains=contact, dt=cfg.dt)
    assert report.dynamics_defect < 1e-10
    assert report.feasible, report.reason
    assert deviation(ctx, xs, solver.xs) <= 2.0 * iterate.dynamics_defect
    assert np.all(np.abs(us) <= np.asarray(ctx.effort) + 1e-12)
    gains = feedback_gains(shooting, solver.xs, solver.us)
    xs2, _ = closed_loop_rollout(
        ctx, shooting.runningModels, shooting.x0, solver.xs, solver.us, gains
    )
    assert deviation(ctx, xs2, xs) <= 0.25 * iterate.dynamics_defect


def test_open_loop_rollout_diverges_where_the_closed_loop_does_not(ctx, gappy):
    """Without feedback the same controls leave the iterate (the floating base falls
    away from it): the gains are what keep the rollout a plan."""
    _, _, _, shooting, solver = gappy
    zero = [np.zeros_like(k) for k in solver.K]
    try:
        xs, _ = closed_loop_rollout(
            ctx, shooting.runningModels, shooting.x0, solver.xs, solver.us, zero
        )
    except FloatingPointError:
        return
    assert deviation(ctx, xs, solver.xs) > 10.0 * DEFECT_TOL


def test_stop_test_returns_the_rollout_the_check_accepts_and_none_without_rollouts(ctx, gappy):
    problem, cfg, ts, _, solver = gappy
    cfg = dataclasses.replace(cfg, feasibility_check_every=5, closure_gap=0.0)
    plan = feasible_test(ctx, cfg, problem, ts)(solver)
    assert plan is not None and plan.rollout and not plan.closed
    assert checked(ctx, problem, ts, cfg, plan.xs, plan.us).feasible
    never = dataclasses.replace(cfg, rollout_gap=0.0)
    assert feasible_test(ctx, never, problem, ts)(solver) is None


def test_stop_test_tries_the_gap_closure_first(ctx, gappy):
    """Within ``closure_gap`` the stop test returns the iterate's gap closure: no gaps
    (round-off under the independent check), accepted, close to the iterate."""
    problem, cfg, ts, _, solver = gappy
    cfg = dataclasses.replace(cfg, feasibility_check_every=5)
    assert cfg.closure_gap > cfg.rollout_gap
    plan = feasible_test(ctx, cfg, problem, ts)(solver)
    assert plan is not None and plan.closed and not plan.rollout
    report = checked(ctx, problem, ts, cfg, plan.xs, plan.us)
    assert report.feasible, report.reason
    assert report.dynamics_defect < 1e-5  # the limit and cone pulls are steps of their own
    iterate = checked(ctx, problem, ts, cfg, solver.xs, solver.us)
    assert deviation(ctx, plan.xs, solver.xs) <= 2.0 * iterate.dynamics_defect
