"""Stage 1 and Stage 2 on one sequence per testbed: feasibility of the guides, checked
independently of the solver (regions, reachable sets, contacts, proxies' α)."""

from __future__ import annotations

import numpy as np

from cwbp_planner.guides.schedule import frame_schedules
from cwbp_planner.guides.solve import check_guide
from cwbp_planner.guides.stage1 import FRAMES

TOL = 1e-6  # [m] region / reach violation accepted (IPOPT relaxes bounds by ~1e-8)


def test_stage1_guide_is_feasible(plan, ci_sequence: str) -> None:
    tb, seq, xy, guide = plan(ci_sequence, stage2=False)
    assert set(guide.stats) == {"stage1"} and guide.stats["stage1"].success
    assert set(guide.control_points) == set(FRAMES)
    r = check_guide(tb, seq, xy, guide)
    assert r.region <= TOL, r
    assert r.reach <= TOL, r
    assert r.contact <= 1e-9, r


def test_stage2_guide_is_self_collision_free_at_control_points(plan, ci_sequence: str) -> None:
    tb, seq, xy, guide = plan(ci_sequence)
    assert guide.stats["stage1"].success and guide.stats["stage2"].success
    r = check_guide(tb, seq, xy, guide, samples_per_segment=20)
    assert r.region <= TOL and r.reach <= TOL and r.contact <= 1e-9, r
    assert r.alpha_control_points >= 1 - 1e-6, r
    # Between control points α may dip (the paper's convex-hull argument); report it.
    print(
        f"{ci_sequence}: min alpha at control points {r.alpha_control_points:.4f}, "
        f"dense (20 per segment) {r.alpha_dense:.4f}"
    )
    assert r.alpha_dense > 0.8, r


def test_guide_is_c2_and_at_rest_at_contacts(plan, ci_sequence: str) -> None:
    tb, seq, xy, guide = plan(ci_sequence)
    T = guide.segment_times
    assert np.all(np.diff(T) > 0) and np.isclose(T[-1], seq.duration)
    starts = np.concatenate([[0.0], np.cumsum([p.duration for p in seq.phases])])
    assert np.all(np.isin(np.round(starts, 9), np.round(T, 9)))  # phases start on joints
    schedules = frame_schedules(tb, seq, xy, guide.control_points)
    eps = 1e-7
    for f in guide.control_points:
        for order in (0, 1, 2):
            left = guide.evaluate(f, T[1:-1] - eps, order)
            right = guide.evaluate(f, T[1:-1] + eps, order)
            scale = 1.0 + np.abs(left).max()
            assert np.abs(left - right).max() < 1e-4 * scale, (f, order)
        for s, i in enumerate(guide.phase_of_segment):  # fixed phases: at rest
            if schedules[f].fixed[int(i)]:
                t = np.linspace(T[s], T[s + 1], 5)
                assert np.abs(guide.evaluate(f, t, 1)).max() < 1e-8, (f, s)


def test_goals_reached_and_regions_recorded(plan, ci_sequence: str) -> None:
    tb, seq, xy, guide = plan(ci_sequence)
    schedules = frame_schedules(tb, seq, xy, guide.control_points)
    ends = np.concatenate([np.cumsum([p.duration for p in seq.phases])])
    for f, sch in schedules.items():
        for i, phase in enumerate(seq.phases):
            moving = [
                s for s, p in enumerate(guide.phase_of_segment) if p == i and not sch.fixed[i]
            ]
            assert all(guide.regions[f][s] for s in moving), (f, i)
            g = phase.goal(f)
            if g is not None and not g.from_knee_style:
                assert np.allclose(guide.evaluate(f, ends[i])[0], g.position, atol=1e-9), (f, i)
    # Stage 2 keeps Stage 1's statistics beside its own.
    assert guide.stats["stage2"].extra["min_alpha_control_points"] >= 1 - 1e-6
    assert guide.stats["stage1"].time > 0 and guide.stats["stage2"].iterations >= 0


def test_knee_foot_distance_stays_near_the_shank_length(plan, ci_sequence: str) -> None:
    """The shank band keeps the knee-sole distance of the guides near the rigid shank's
    (0.347 m standing; the band holds control points in 0.30-0.37 m, the curve between
    them dips a little): with RigL alone it collapsed to 1-2 cm mid-swing."""
    _, _, _, guide = plan(ci_sequence)
    ts = np.linspace(0.0, guide.segment_times[-1], 600)
    for side in ("left", "right"):
        d = np.array(
            [
                np.linalg.norm(
                    guide.positions(t)[f"{side}_knee"] - guide.positions(t)[f"{side}_foot"]
                )
                for t in ts
            ]
        )
        assert d.min() > 0.27 and d.max() < 0.38, (side, d.min(), d.max())
