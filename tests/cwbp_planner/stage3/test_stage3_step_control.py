"""``Stage3Config.step_control="levenberg-marquardt"``: one CSQP iteration per call under
the l1 merit, its proximal regularisation scheduled on the step length accepted."""

from __future__ import annotations

import dataclasses
import itertools

import mim_solvers
import numpy as np
import pytest

pytest.importorskip("crocoddyl")

from cwbp_planner.stage3 import solve_stage3
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import (
    PassStats,
    _LevenbergMarquardt,
    pass2_config,
    run_csqp,
)
from cwbp_planner.stage3.polish import check_result

LM = dataclasses.replace(
    Stage3Config(), step_control="levenberg-marquardt", feasibility_check_every=0
)


class _Step:
    """A solver after one call: direction ``du`` and controls moved by ``alpha du``."""

    def __init__(self, us, alpha: float):
        self.du = [np.array([1.0, -2.0]) for _ in us]
        self.us = [u + alpha * d for u, d in zip(us, self.du, strict=True)]


@pytest.mark.parametrize(("alpha", "factor"), [(1.0, 0.1), (0.5, 1.0), (0.25, 10.0), (0.0, 10.0)])
def test_the_regularisation_follows_the_accepted_step(alpha, factor):
    lm = _LevenbergMarquardt(LM)
    us = [np.zeros(2), np.ones(2)]
    lm.update(_Step(us, alpha), us)
    assert lm.alphas == [pytest.approx(alpha)]
    assert lm.reg == pytest.approx(LM.lm_reg_init * factor)


def test_the_regularisation_stays_within_its_bounds():
    lm = _LevenbergMarquardt(LM)
    us = [np.zeros(2)]
    for _ in range(30):
        lm.update(_Step(us, 1.0), us)
    assert lm.reg == LM.lm_reg_min
    for _ in range(30):
        lm.update(_Step(us, 0.0), us)
    assert lm.reg == LM.lm_reg_max


def test_pass_2_and_the_polish_take_their_own_step_control():
    cfg = Stage3Config(step_control_pass2="levenberg-marquardt")
    assert cfg.step_control == "mim"
    assert pass2_config(cfg).step_control == "levenberg-marquardt"


class _FakeSolver:
    """Accepts ``alphas[i]`` of a unit direction at its i-th call; records what it was
    asked (iterations, reginit)."""

    def __init__(self, alphas: list[float]):
        self.alphas, self.asked = alphas, []
        self.xs, self.us = [np.zeros(1)], [np.zeros(1)]
        self.du = [np.ones(1)]
        self.iter, self.cost, self.KKT = 0, 1.0, 1.0
        self.gap_norm = self.constraint_norm = 1.0
        self.max_solve_time = 0.0

    def setCallbacks(self, callbacks):
        self.callbacks = callbacks

    def solve(self, xs, us, n, is_feasible, reginit):
        alpha = self.alphas[len(self.asked)]
        self.asked.append((n, reginit))
        self.us = [u + alpha * d for u, d in zip(us, self.du, strict=True)]
        self.iter = int(alpha > 0)
        return False


def test_each_call_is_one_iteration_at_the_scheduled_regularisation():
    # full, full, none, 1/4, 1/2, full
    solver = _FakeSolver([1.0, 1.0, 0.0, 0.25, 0.5, 1.0])
    stats = PassStats()
    _, us = run_csqp(solver, [np.zeros(1)], [np.zeros(1)], 6, stats, LM, early_stop=False)
    r0 = LM.lm_reg_init
    assert [n for n, _ in solver.asked] == [1] * 6
    expected = [r0, r0 / 10, r0 / 100, r0 / 10, r0, r0]
    assert [reg for _, reg in solver.asked] == pytest.approx(expected)
    # A call that accepts no step counts against the budget (its QP ran).
    assert stats.iterations == 6
    assert us[0][0] == pytest.approx(1.0 + 1.0 + 0.25 + 0.5 + 1.0)


def _merit_trace(solver, mu: float) -> list[float]:
    """The l1 merit of each iterate a CSQP call starts from (a callback after its QP)."""
    trace: list[float] = []

    class _Merit(mim_solvers.CallbackAbstract):
        def __call__(self, s, *args):
            trace.append(float(s.cost) + mu * (float(s.gap_norm) + float(s.constraint_norm)))

    callback = _Merit()
    mim_solvers.CallbackAbstract.__init__(callback)
    solver.setCallbacks([callback])
    return trace


def test_the_merit_of_the_iterates_never_rises_and_the_plan_is_feasible(ctx, flat):
    problem = flat.problem(ctx)
    cfg = dataclasses.replace(flat.CFG, step_control="levenberg-marquardt")
    _, solver, xs0, us0 = flat.seeded_solver(ctx, problem, cfg)
    assert not solver.use_filter_line_search and solver.mu_dynamic == cfg.lm_mu
    trace = _merit_trace(solver, cfg.lm_mu)
    stats = PassStats()
    run_csqp(solver, xs0, us0, 30, stats, cfg, early_stop=False)
    assert stats.converged  # CSQP's KKT test, within the budget (9 iterations)
    assert len(trace) == stats.iterations
    assert all(b <= a * (1 + 1e-9) for a, b in itertools.pairwise(trace))
    assert trace[-1] < 0.5 * trace[0]  # it moves, too

    result = solve_stage3(problem, cfg, ctx)
    report = check_result(ctx, problem, result, cfg)
    assert report.feasible, report.reason
    assert report.contact_offset < 0.01
