"""`collision_pass.solve_pass2`: which pass-2 attempts run (the one-round pull-out, the
continuation), which is kept, and how many continuation rounds the active-set round
inherits (the passes themselves stand in: each attempt ends with set gaps)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("crocoddyl")
pytest.importorskip("mim_solvers")

from cwbp_planner.stage3 import collision_pass
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import PassStats


@pytest.fixture
def fake(monkeypatch):
    """Each attempt with R rounds ends with gaps ``calls["gaps"][R]`` and a plan whose
    states are R; records the rounds of each attempt and of the active-set round."""
    calls: dict = {"rounds": [], "active_set_rounds": [], "gaps": {}}

    def run(ctx, cfg, cfg2, problem, ts, xs, us, active, rounds, stats):
        calls["rounds"].append(rounds)
        stats.gap_norm, stats.constraint_norm = calls["gaps"][rounds], 0.0
        return [np.full(1, float(rounds))], [np.zeros(1)]

    def active_set_round(ctx, cfg, cfg2, problem, ts, start, st, xs, active, rounds, *_):
        calls["active_set_rounds"].append(rounds)
        return None

    monkeypatch.setattr(collision_pass, "collision_pass", run)
    monkeypatch.setattr(collision_pass, "active_set_round", active_set_round)
    monkeypatch.setattr(collision_pass, "active_collision_pairs", lambda *a: [[0]])
    monkeypatch.setattr(collision_pass, "falls_back_to_pass1", lambda *a: False)
    return calls


def _solve(cfg: Stage3Config):
    passes = {"pass1": PassStats(gap_norm=1.0)}
    xs, _ = collision_pass.solve_pass2(None, cfg, None, None, [np.zeros(1)], [], passes)
    return float(xs[0][0]), passes


PULL_OUT = dataclasses.replace(Stage3Config(), pass2_pull_out=True)


def test_pull_out_then_continuation_keeps_the_smaller_gaps(fake):
    """With the pull-out: it runs first, then (its gaps 0.5 > 1e-2) the 3-round
    continuation; the continuation's smaller gaps win, and the active-set round gets its
    3 rounds."""
    fake["gaps"] = {1: 0.5, 3: 0.2}
    kept, passes = _solve(PULL_OUT)
    assert fake["rounds"] == [1, 3] and kept == 3.0
    assert passes["pass2"].rejected and not passes["pass2_continuation"].rejected
    assert fake["active_set_rounds"] == [3]


def test_a_consistent_pull_out_needs_no_continuation(fake):
    fake["gaps"] = {1: 1e-3, 3: 0.0}
    kept, passes = _solve(PULL_OUT)
    assert fake["rounds"] == [1] and kept == 1.0 and "pass2_continuation" not in passes
    assert fake["active_set_rounds"] == [1]


def test_the_default_runs_the_continuation_alone(fake):
    """The shipped ``pass2_pull_out`` False: no 40-iteration pull-out first; with one round
    (no continuation to run instead) the pull-out stays."""
    assert not Stage3Config().pass2_pull_out
    fake["gaps"] = {1: 1e-3, 3: 0.5}
    kept, passes = _solve(Stage3Config())
    assert fake["rounds"] == [3] and kept == 3.0 and "pass2" not in passes
    assert not passes["pass2_continuation"].rejected and fake["active_set_rounds"] == [3]
    fake["rounds"].clear()
    one = dataclasses.replace(Stage3Config(), pass2_pull_out=False, collision_rounds=1)
    kept, passes = _solve(one)
    assert fake["rounds"] == [1] and kept == 1.0 and "pass2" in passes
