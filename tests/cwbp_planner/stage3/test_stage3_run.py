"""`csqp.run_csqp`: the chunked CSQP driver (iteration budget in chunks, retried calls)."""

from __future__ import annotations

import dataclasses

import pytest

pytest.importorskip("crocoddyl")
pytest.importorskip("mim_solvers")

from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import PassStats, StopPlan, run_csqp


class FakeSolver:
    """Stands in for `mim_solvers.SolverCSQP`: ``steps[i]`` iterations accepted by the
    i-th ``solve`` call (0 = the line search rejected the first step); the gaps stay
    above the early-stop threshold, so only the budget and the time cap end `run_csqp`."""

    def __init__(self, steps: list[int]):
        self.steps, self.calls = steps, 0
        self.xs, self.us = [0.0], [0.0]
        self.iter, self.cost = 0, 100.0
        self.gap_norm, self.constraint_norm, self.KKT = 1.0, 1.0, 1.0
        self.max_solve_time = 0.0

        self.callbacks = []

    def setCallbacks(self, callbacks):
        self.callbacks = list(callbacks)

    def solve(self, xs, us, n, is_feasible, reginit=float("nan")):
        self.reginit = reginit
        accepted = self.steps[min(self.calls, len(self.steps) - 1)]
        self.calls += 1
        self.iter = 0
        for _ in range(min(accepted, n)):  # CSQP: an iteration, then the callbacks
            self.iter += 1
            for cb in self.callbacks:
                cb(self)
            if self.max_solve_time < 1e-9:  # the budget a callback exhausted
                break
        return False


CFG = dataclasses.replace(Stage3Config(), early_stop_every=10, max_solve_time=5.0)


def test_run_calls_again_after_a_call_that_accepts_no_step():
    # Each call runs more ADMM iterations on the same QP (mim-solvers keeps its duals),
    # which is what lets a rejected first step pass later.
    solver = FakeSolver([10, 0, 0, 10])
    stats = PassStats()
    run_csqp(solver, [0.0], [0.0], 30, stats, CFG)
    assert solver.calls == 5  # 10, 0, 0, 10, 10
    assert stats.iterations == 30
    assert stats.idle_calls == 2 and stats.idle_time >= 0.0
    assert not stats.converged


def test_idle_call_budget_ends_a_run_after_that_many_rejections_in_a_row():
    """With ``max_idle_calls`` 2, two rejected calls in a row end the run (its iterate
    is the last accepted one); one rejection between accepted chunks does not; without
    the budget a run that never accepts a step again spins to the time cap."""
    cfg = dataclasses.replace(CFG, max_idle_calls=2)
    solver, stats = FakeSolver([10, 0, 10, 0, 0, 10]), PassStats()
    run_csqp(solver, [0.0], [0.0], 60, stats, cfg)
    assert solver.calls == 5 and stats.iterations == 20 and stats.idle_calls == 3
    cfg = dataclasses.replace(CFG, max_solve_time=0.05, max_idle_calls=0)
    solver, stats = FakeSolver([10, 0]), PassStats()
    run_csqp(solver, [0.0], [0.0], 60, stats, cfg)
    assert stats.iterations == 10 and solver.calls > 10 and stats.idle_calls == solver.calls - 1


def test_run_spends_the_budget_in_chunks_while_steps_are_accepted():
    solver = FakeSolver([10])
    stats = PassStats()
    run_csqp(solver, [0.0], [0.0], 35, stats, CFG)
    assert solver.calls == 4  # 10 + 10 + 10 + 5
    assert stats.iterations == 35


def test_run_without_early_stop_calls_the_solver_once():
    solver = FakeSolver([0])
    stats = PassStats()
    run_csqp(solver, [0.0], [0.0], 60, stats, CFG, early_stop=False)
    assert solver.calls == 1
    assert stats.iterations == 0


def test_feasibility_stop_ends_at_the_first_check_after_the_plan_becomes_feasible():
    """A plan that the stop test accepts from iteration k on ends at the first check
    after k (every ``feasibility_check_every`` iterations, in one solver call); one it
    never accepts runs to the budget, its last iterate tested once more."""
    cfg = dataclasses.replace(CFG, early_stop_every=0, feasibility_check_every=5)
    for k, expected in ((12, 15), (5, 5), (1, 5)):
        solver, checks = FakeSolver([100]), []

        def feasible(s, checks=checks, k=k):
            checks.append(s.iter)
            return StopPlan(s.xs, s.us) if s.iter >= k else None

        stats = PassStats()
        run_csqp(solver, [0.0], [0.0], 40, stats, cfg, stop=feasible)
        assert stats.iterations == expected and stats.stopped_feasible
        assert checks == list(range(5, expected + 1, 5)) and solver.calls == 1
    solver, stats = FakeSolver([100]), PassStats()
    run_csqp(solver, [0.0], [0.0], 40, stats, cfg, stop=lambda s: None)
    assert stats.iterations == 40 and not stats.stopped_feasible and solver.calls == 1


def test_feasibility_stop_tests_the_last_iterate_and_keeps_the_plan_it_returns():
    """The stop test's plan (here not the iterate: a rollout) is what `run_csqp` returns;
    a budget that ends between checks has its last iterate tested once."""
    cfg = dataclasses.replace(CFG, early_stop_every=0, feasibility_check_every=5)
    solver, checks = FakeSolver([100]), []
    plan = StopPlan([1.0, 2.0], [3.0], rollout=True)

    def last_only(s):
        checks.append(s.iter)
        return plan if s.iter == 12 else None

    stats = PassStats()
    xs, us = run_csqp(solver, [0.0], [0.0], 12, stats, cfg, stop=last_only)
    assert checks == [5, 10, 12] and stats.stopped_feasible and stats.rolled_out
    assert [float(x) for x in xs] == plan.xs and [float(u) for u in us] == plan.us


class RunawaySolver(FakeSolver):
    """A solver whose cost is multiplied by ``growth`` at every iteration."""

    def __init__(self, growth: float):
        super().__init__([100])
        self.growth = growth

    def solve(self, xs, us, n, is_feasible, reginit=float("nan")):
        self.calls += 1
        self.iter = 0
        for _ in range(n):
            self.iter += 1
            self.cost *= self.growth
            for cb in self.callbacks:
                cb(self)
            if self.max_solve_time < 1e-9:
                break
        return False


def test_a_pass_whose_cost_runs_away_ends_as_diverged():
    """With ``diverge_ratio`` 10, a cost doubling every iteration ends the solve at the
    first iterate above 10x the first one (iteration 5: 2^4 = 16 > 10), flagged
    ``diverged``; a cost that falls runs its budget; without the ratio nothing stops."""
    cfg = dataclasses.replace(CFG, early_stop_every=0)
    for growth, ratio, iterations, diverged in ((2.0, 10.0, 5, True), (0.5, 10.0, 30, False),
                                                (2.0, 0.0, 30, False)):  # fmt: skip
        solver, stats = RunawaySolver(growth), PassStats()
        run_csqp(solver, [0.0], [0.0], 30, stats, cfg, diverge_ratio=ratio)
        assert (stats.iterations, stats.diverged) == (iterations, diverged), growth
