"""Stage 3 warm-started from a plan at another spawn: the retargeting moves every held
contact by the change of its target and nothing else, the source is checked, and one
warm-started plan passes the independent check (dynamics defect recomputed)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("crocoddyl")

from cwbp_gym.dataset import load_dataset
from cwbp_gym.errors import CwbpError
from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_gym.robot import FOOT_FRAMES
from cwbp_planner.pipeline.plan import stage3_inputs
from cwbp_planner.stage3 import RobotContext
from cwbp_planner.stage3.problem import phase_index
from cwbp_planner.stage3.warm_start import check_source, frame_shifts, retarget_states

#: A published dataset (files never change), not the default, which moves on.
DATASET = "cwbp-g1-v11"
SEQUENCE = "hole_step_on"


@pytest.fixture(scope="module")
def setting():
    seq = load_sequence(SEQUENCE)
    tb = load_testbed(seq.testbed)
    plans = load_dataset(DATASET, sequence=SEQUENCE).plans
    _, _, obstacles = stage3_inputs(tb, seq, plans[0].initial_base_xy)
    return tb, seq, plans, RobotContext.build(obstacles, tb.joint_limits)


def _frames(model, data, q, frames):
    pin.framesForwardKinematics(model, data, q)
    return {f: data.oMf[model.getFrameId(f)].copy() for f in frames}


def test_retarget_moves_each_held_contact_by_its_target_change(setting):
    tb, seq, plans, ctx = setting
    src = plans[0]
    xy = np.asarray(src.initial_base_xy) + np.array([0.012, -0.008])
    _, src_phases, _ = stage3_inputs(tb, seq, src.initial_base_xy)
    q0, phases, _ = stage3_inputs(tb, seq, xy)
    x0 = np.r_[q0, np.zeros(ctx.model.nv)]
    xs_src = np.c_[src.q, src.v]
    xs = retarget_states(ctx, src_phases, phases, src.t, xs_src, x0)
    model, nq = ctx.model, ctx.model.nq
    data = model.createData()
    np.testing.assert_array_equal(xs[0], x0)
    moved_start = 0
    for k in range(1, len(src.t)):
        i = phase_index(phases, src.t[k])
        old = {c.frame: c for c in src_phases[i].contacts}
        frames = [c.frame for c in phases[i].contacts]
        before = _frames(model, data, xs_src[k, :nq], frames)
        after = _frames(model, data, xs[k, :nq], frames)
        for c in phases[i].contacts:
            want = np.asarray(c.position) - np.asarray(old[c.frame].position)
            got = after[c.frame].translation - before[c.frame].translation
            np.testing.assert_allclose(got, want, atol=2e-5, err_msg=f"{c.frame} at knot {k}")
            moved_start += bool(np.linalg.norm(want) > 1e-3)
            if c.frame in FOOT_FRAMES:  # a foot keeps its orientation on the surface
                rot = pin.log3(after[c.frame].rotation.T @ before[c.frame].rotation)
                assert np.abs(rot).max() < 2e-5
    assert moved_start > 0  # the start contacts did move with the spawn
    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    assert np.all(xs[:, 7:nq] >= lo) and np.all(xs[:, 7:nq] <= hi)
    assert np.isfinite(xs).all()


def test_retarget_to_the_same_spawn_changes_nothing_but_the_start(setting):
    tb, seq, plans, ctx = setting
    src = plans[0]
    _, phases, _ = stage3_inputs(tb, seq, src.initial_base_xy)
    xs_src = np.c_[src.q, src.v]
    xs = retarget_states(ctx, phases, phases, src.t, xs_src, xs_src[0])
    # Only the joints the source left within LIMIT_INSET of a limit may move, by that much.
    np.testing.assert_allclose(xs, xs_src, atol=1.01e-4)


def test_frame_shifts_interpolate_a_swing_frame_between_its_holds(setting):
    tb, seq, plans, _ = setting
    ts = plans[0].t
    _, zero, _ = stage3_inputs(tb, seq, tb.start.base_xy)
    d = np.array([0.02, -0.01, 0.0])
    _, moved, _ = stage3_inputs(tb, seq, np.asarray(tb.start.base_xy) + d[:2])
    shifts = frame_shifts(zero, moved, ts)
    for f, s in shifts.items():
        held0 = any(c.frame == f for c in zero[0].contacts)
        # A start contact moves with the spawn; every later target stays where it is.
        np.testing.assert_allclose(s[0], d if held0 else s[0], atol=1e-12)
        assert np.all(np.linalg.norm(s, axis=1) <= np.linalg.norm(d) + 1e-12)
        steps = np.linalg.norm(np.diff(s, axis=0), axis=1)
        assert steps.max() <= np.linalg.norm(d) * np.diff(ts).max() / 0.1  # no jump
    with pytest.raises(CwbpError, match="contact phases"):
        frame_shifts(zero[:-1], moved, ts)


def test_check_source_names_what_does_not_match(setting):
    plans = setting[2]
    src = plans[0]
    check_source(src, SEQUENCE, src.knee_style, src.t)
    with pytest.raises(CwbpError, match="hole_step_over"):
        check_source(src, "hole_step_over", src.knee_style, src.t)
    with pytest.raises(CwbpError, match="knots"):
        check_source(src, SEQUENCE, src.knee_style, src.t[:-1])


def test_warm_started_plan_passes_the_independent_check(setting):
    """A plan from a spawn 6 mm from its source's is feasible, without either pass, and
    the dataset's own dynamics-defect recomputation agrees."""
    from cwbp_gym.dataset import read_meta
    from cwbp_planner.pipeline import job
    from cwbp_planner.pipeline.plan import plan

    tb, seq, plans, _ = setting
    by_id = {p.job_id: p for p in plans}
    src, target = by_id["c61119c10eb2bcb1"], by_id["68970a8fa225f4a9"]
    r = plan(tb, seq, target.initial_base_xy, warm_start=src)
    assert r.report.feasible, r.report.reason
    iters = r.plan.solver_iterations
    assert not any(k.startswith(("stage3_pass1", "stage3_pass2")) for k in iters), iters
    assert json.loads(r.plan.job_spec)["warm_start"] == "#c61119c10eb2bcb1"
    assert r.plan.job_id != target.job_id  # another job than the plan from scratch
    assert job.dynamics_defect(r.plan, read_meta(DATASET)) <= 1e-3


def _attempt(defect: float, *names: str):
    from cwbp_planner.stage3.csqp import PassStats, Stage3Result
    from cwbp_planner.stage3.feasibility import FeasibilityReport

    result = Stage3Result(
        t=np.zeros(2), xs=np.full((2, 1), defect), us=np.zeros((1, 1)), forces={},
        phase_index=np.zeros(2, int), passes={n: PassStats(iterations=1) for n in names},
    )  # fmt: skip
    report = FeasibilityReport(
        feasible=defect <= 1e-3, reason="", dynamics_defect=defect, max_penetration=0.0,
        joint_position_violation=0.0, joint_velocity_violation=0.0, torque_violation=0.0,
        cone_violation=0.0,
    )  # fmt: skip
    return result, report


def test_keep_closer_keeps_the_better_attempt_with_both_attempts_passes():
    from cwbp_planner.pipeline.plan import keep_closer

    warm = _attempt(2e-3, "warm_start", "gap_closure", "polish")
    scratch = _attempt(5e-4, "pass1", "pass2_continuation")
    result, report = keep_closer(warm, scratch, prefix="warm_")
    assert report is scratch[1] and result.xs[0, 0] == 5e-4
    assert list(result.passes) == [
        "warm_start", "warm_gap_closure", "warm_polish", "pass1", "pass2_continuation"
    ]  # fmt: skip
    assert all(result.passes[k].rejected for k in ("warm_start", "warm_polish"))
    assert not result.passes["pass1"].rejected
    # The warm attempt wins a tie, and then the scratch passes are the rejected ones.
    warm, scratch = _attempt(2e-3, "warm_start"), _attempt(2e-3, "pass1")
    result, report = keep_closer(warm, scratch, prefix="warm_")
    assert report is warm[1] and result.passes["pass1"].rejected
    assert not result.passes["warm_start"].rejected


def test_an_infeasible_warm_start_is_planned_from_scratch_too(setting, monkeypatch):
    """The wiring of `plan`: the warm attempt first, the two passes only when its plan is
    rejected (both replaced by fakes here: the real scratch plan takes minutes)."""
    import importlib

    plan_module = importlib.import_module("cwbp_planner.pipeline.plan")
    tb, seq, plans, _ = setting
    by_id = {p.job_id: p for p in plans}
    src, target = by_id["c61119c10eb2bcb1"], by_id["68970a8fa225f4a9"]
    calls = []

    def attempt(guess, defect, *names):
        result, report = _attempt(defect, *names)
        return dataclasses.replace(guess, passes=result.passes), report

    def fake_warm(ctx, problem, cfg, candidates):
        from cwbp_planner.stage3.warm_start import warm_start_result

        calls.append("warm")
        assert [c[0].job_id for c in candidates] == [src.job_id]
        fake_warm.guess, _ = warm_start_result(ctx, cfg, problem, *candidates[0])
        return attempt(fake_warm.guess, 5e-2, "warm_start", "polish")

    def fake_scratch(ctx, problem, cfg):
        calls.append("scratch")
        return attempt(fake_warm.guess, 1e-1, "pass1")

    monkeypatch.setattr(plan_module, "solve_warm", fake_warm)
    monkeypatch.setattr(plan_module, "solve_from_scratch", fake_scratch)
    r = plan_module.plan(tb, seq, target.initial_base_xy, warm_start=src)
    assert calls == ["warm", "scratch"]
    iters = r.plan.solver_iterations
    assert "stage3_warm_start" in iters and "stage3_warm_polish" in iters
    assert "stage3_pass1" in iters  # the scratch attempt ran and is recorded
    # Without the fallback the warm attempt's plan is the plan, infeasible as it is.
    calls.clear()
    r = plan_module.plan(tb, seq, target.initial_base_xy, warm_start=src, warm_fallback=False)
    assert calls == ["warm"] and not r.plan.feasibility.feasible
    assert "stage3_pass1" not in r.plan.solver_iterations


def test_the_guess_forces_are_crocoddyls_contact_forces(setting):
    """The retargeted guess takes its contact wrenches from the independent check's
    constrained dynamics: they agree with crocoddyl's contact models on every knot."""
    from cwbp_planner.pipeline.baselines import build_guide
    from cwbp_planner.pipeline.config import pipeline_config
    from cwbp_planner.pipeline.plan import stage3_setup
    from cwbp_planner.stage3.csqp import knot_forces
    from cwbp_planner.stage3.warm_start import warm_start_result

    tb, seq, plans, _ = setting
    by_id = {p.job_id: p for p in plans}
    src, target = by_id["c61119c10eb2bcb1"], by_id["68970a8fa225f4a9"]
    cfg = pipeline_config("full", tb.name)
    xy = target.initial_base_xy
    ctx, _, problem = stage3_setup(tb, seq, xy, cfg, build_guide(tb, seq, xy, cfg))
    _, src_phases, _ = stage3_inputs(tb, seq, src.initial_base_xy)
    guess, report = warm_start_result(ctx, cfg.stage3, problem, src, src_phases)
    assert not report.feasible and report.dynamics_defect > 1e-3  # the closure's work
    want = knot_forces(
        ctx, cfg.stage3, problem, guess.t, list(guess.xs), list(guess.us), sorted(guess.forces)
    )
    assert sorted(want) == sorted(guess.forces)
    for f, w in want.items():
        np.testing.assert_allclose(guess.forces[f], w, atol=1e-6 * np.abs(w).max(), err_msg=f)


def test_sources_are_tried_closest_first_until_one_ends_feasible(monkeypatch):
    """`solve_warm`'s policy, attempts replaced by fakes of given defects: it stops at the
    first feasible attempt, keeps the closest to feasible when none is, and records every
    other attempt's passes as rejected "candidate{i}_" passes."""
    from cwbp_planner.stage3 import warm_start

    defects = []

    def fake_attempt(ctx, problem, cfg, source, phases):
        defects.append(source)
        return _attempt(source, "warm_start", "polish")

    monkeypatch.setattr(warm_start, "warm_attempt", fake_attempt)
    result, report = warm_start.solve_warm(None, None, None, [(5e-2, ()), (5e-4, ()), (1.0, ())])
    assert defects == [5e-2, 5e-4]  # the third source is never tried
    assert report.feasible and result.xs[0, 0] == 5e-4
    assert result.passes["candidate0_polish"].rejected and not result.passes["polish"].rejected
    assert not any(k.startswith("candidate1_") for k in result.passes)
    defects.clear()
    result, report = warm_start.solve_warm(None, None, None, [(5e-2, ()), (2e-2, ()), (2e-2, ())])
    assert defects == [5e-2, 2e-2, 2e-2] and result.xs[0, 0] == 2e-2  # the earlier of a tie
    assert {k for k in result.passes if k.startswith("candidate")} == {
        "candidate0_warm_start", "candidate0_polish", "candidate2_warm_start", "candidate2_polish"
    }  # fmt: skip
    with pytest.raises(CwbpError, match="no source plan"):
        warm_start.solve_warm(None, None, None, [])


def test_a_feasible_first_source_is_the_plan(setting):
    """From the plan 6 mm away, listed before the farthest one: feasible, and the farther
    source is never tried."""
    from cwbp_planner.pipeline.plan import plan

    tb, seq, plans, _ = setting
    by_id = {p.job_id: p for p in plans}
    near, target = by_id["c61119c10eb2bcb1"], by_id["68970a8fa225f4a9"]
    far = max(plans, key=lambda p: np.linalg.norm(p.initial_base_xy - target.initial_base_xy))
    r = plan(tb, seq, target.initial_base_xy, warm_start=[near, far])
    assert r.report.feasible, r.report.reason
    assert json.loads(r.plan.job_spec)["warm_start"] == f"#{near.job_id},{far.job_id}"
    assert not any(k.startswith("stage3_candidate") for k in r.plan.solver_iterations)
