"""CSQP's regularisation (``Stage3Config.csqp_reg``): a proximal term on every step,
which shortens the steps and leaves the plan the independent check accepts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("crocoddyl")
pytest.importorskip("mim_solvers")

from cwbp_planner.stage3 import solve_stage3
from cwbp_planner.stage3.csqp import PassStats, run_csqp
from cwbp_planner.stage3.polish import check_result


def _first_step(flat, ctx, problem, cfg, reg: float | None) -> float:
    """The largest state change [tangent units] of one CSQP iteration from the seed."""
    shooting, solver, xs0, us0 = flat.seeded_solver(ctx, problem, cfg)
    reg_cfg = dataclasses.replace(cfg, csqp_reg=reg)
    xs, _ = run_csqp(solver, xs0, us0, 1, PassStats(), reg_cfg, early_stop=False)
    state = shooting.runningModels[0].state
    return max(float(np.abs(state.diff(a, b)).max()) for a, b in zip(xs0, xs, strict=True))


def test_the_regularisation_reaches_the_solver_and_shortens_its_steps(ctx, flat):
    problem = flat.problem(ctx)
    cfg = flat.CFG
    free = _first_step(flat, ctx, problem, cfg, None)  # mim-solvers' reg_min
    damped = _first_step(flat, ctx, problem, cfg, 1e3)
    assert free > 1e-3  # the seed is not the solution: the first step moves it
    # The gaps the step closes are not damped, so it is shorter, not zero (2.1 -> 0.74).
    assert damped < 0.5 * free


def test_a_regularised_stage3_plans_the_flat_ground_feasibly(ctx, flat):
    problem = flat.problem(ctx)
    cfg = dataclasses.replace(flat.CFG, csqp_reg=1e-2)
    result = solve_stage3(problem, cfg, ctx)
    report = check_result(ctx, problem, result, cfg)
    assert report.feasible, report.reason
    # The stance feet stay on their targets (the position gain and the landing bound).
    assert report.contact_offset < 0.01
