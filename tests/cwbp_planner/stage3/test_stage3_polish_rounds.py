"""`polish.polish_plan`: how many polishes run, from where, and which plan is kept (the
polish itself and the check stand in: a polish moves a plan's defect by a set factor)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("crocoddyl")
pytest.importorskip("mim_solvers")

from cwbp_planner.stage3 import polish
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import PassStats, Stage3Result
from cwbp_planner.stage3.feasibility import FeasibilityReport
from cwbp_planner.stage3.tolerances import DEFECT_TOL


def _report(defect: float) -> FeasibilityReport:
    ok = defect <= DEFECT_TOL
    return FeasibilityReport(
        feasible=ok,
        reason="" if ok else f"dynamics defect {defect:.2e}",
        dynamics_defect=defect,
        max_penetration=0.0,
        joint_position_violation=0.0,
        joint_velocity_violation=0.0,
        torque_violation=0.0,
        cone_violation=0.0,
    )


def _plan(defect: float) -> Stage3Result:
    """A plan whose 'trajectory' is its defect (what the fake check reads back)."""
    return Stage3Result(
        t=np.zeros(2), xs=np.full((2, 1), defect), us=np.zeros((1, 1)), forces={},
        phase_index=np.zeros(2, int), passes={"pass2": PassStats()},
    )  # fmt: skip


@pytest.fixture
def fake(monkeypatch):
    """Each polish multiplies the defect by the next factor; records its starts."""
    calls: dict = {"starts": [], "factors": []}

    def polish_stage3(problem, cfg, ctx, result, *, also=None):
        start = float(result.xs[0, 0])
        calls["starts"].append(start)
        out = _plan(start * calls["factors"][len(calls["starts"]) - 1])
        return dataclasses.replace(out, passes={**result.passes, "polish": PassStats()})

    monkeypatch.setattr(polish, "polish_stage3", polish_stage3)
    monkeypatch.setattr(
        polish, "check_result", lambda ctx, problem, r, cfg: _report(float(r.xs[0, 0]))
    )
    return calls


def test_rounds_go_on_from_each_better_plan_up_to_the_budget(fake):
    """While a polish improves and is still worth one, the next starts from it; with
    three rounds, a defect falling 8e-3 → 4e-3 → 2e-3 → 5e-4 ends feasible, with two it
    stops at 2e-3 (the best so far, kept)."""
    fake["factors"] = [0.5, 0.5, 0.25]
    cfg = dataclasses.replace(Stage3Config(), polish_rounds=3)
    best, report = polish.polish_plan(None, None, cfg, _plan(8e-3), _report(8e-3))
    assert report.feasible and fake["starts"] == [8e-3, 4e-3, 2e-3]
    assert list(best.passes) == ["pass2", "polish", "polish2", "polish3"]
    assert [best.passes[n].rejected for n in ("polish", "polish2", "polish3")] == [
        True, True, False,
    ]  # fmt: skip
    fake["starts"].clear()
    best, report = polish.polish_plan(
        None, None, dataclasses.replace(cfg, polish_rounds=2), _plan(8e-3), _report(8e-3)
    )
    assert not report.feasible and report.dynamics_defect == pytest.approx(2e-3)
    assert fake["starts"] == [8e-3, 4e-3] and "polish3" not in best.passes


def test_a_polish_that_makes_it_worse_ends_the_rounds_and_the_start_is_kept(fake):
    fake["factors"] = [2.0, 0.1, 0.1]
    cfg = dataclasses.replace(Stage3Config(), polish_rounds=3)
    best, report = polish.polish_plan(None, None, cfg, _plan(3e-3), _report(3e-3))
    assert fake["starts"] == [3e-3]
    assert report.dynamics_defect == pytest.approx(3e-3) and best.passes["polish"].rejected
