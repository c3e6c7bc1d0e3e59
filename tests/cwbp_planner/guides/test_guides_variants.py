"""Options of the one planner: Stage 2 on/off, knee frames on/off, knee styles; failures."""

from __future__ import annotations

import pytest

from cwbp_gym.errors import PlanInfeasible
from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_planner.guides.solve import GuideConfig, check_guide, plan_guide, proxy_alpha


def test_stage2_repairs_stage1_self_collisions(plan) -> None:
    tb, _, _, g1 = plan("hole_step_on", stage2=False)
    _, _, _, g2 = plan("hole_step_on")
    a1, a2 = proxy_alpha(g1, tb.start.yaw).min(), proxy_alpha(g2, tb.start.yaw).min()
    assert a1 < 0.9  # Stage 1 keeps frames out of obstacles, not out of each other
    assert a2 >= 1 - 1e-6
    # Warm start: Stage 2 begins at Stage 1's optimum, so its cost rises only a little.
    assert g2.stats["stage2"].objective >= g1.stats["stage1"].objective - 1e-6


def test_without_knee_frames(plan) -> None:
    tb, seq, xy, guide = plan("hole_step_over", use_knees=False)
    assert not any("knee" in f for f in guide.control_points)
    r = check_guide(tb, seq, xy, guide)
    assert r.region <= 1e-6 and r.reach <= 1e-6 and r.alpha_control_points >= 1 - 1e-6


@pytest.mark.parametrize("style", ["trailing", "outward"])
def test_knee_styles_plan(plan, style: str) -> None:
    tb, seq, xy, guide = plan("hole_step_over", knee_style=style)
    assert seq.knee_style == style
    r = check_guide(tb, seq, xy, guide)
    assert r.region <= 1e-6 and r.alpha_control_points >= 1 - 1e-6


def test_knee_style_changes_the_knee_path(plan) -> None:
    _, _, _, a = plan("hole_step_over", knee_style="upright")
    _, _, _, b = plan("hole_step_over", knee_style="trailing")
    assert abs(a.control_points["left_knee"] - b.control_points["left_knee"]).max() > 0.02


def test_failed_solve_raises_plan_infeasible() -> None:
    seq = load_sequence("hole_step_over")
    tb = load_testbed(seq.testbed)
    with pytest.raises(PlanInfeasible) as err:
        plan_guide(tb, seq, tb.start.base_xy, GuideConfig(max_iter=2))
    assert err.value.stage == "stage1"


def test_interior_dcol_samples_close_the_gaps_between_control_points(plan) -> None:
    tb, seq, xy, plain = plan("obstructed_right_step")
    *_, sampled = plan("obstructed_right_step", dcol_samples=9)
    a0 = check_guide(tb, seq, xy, plain).alpha_dense
    a1 = check_guide(tb, seq, xy, sampled).alpha_dense
    print(f"dense min alpha: control points only {a0:.4f}, with 9 samples/segment {a1:.4f}")
    assert a1 > max(a0, 0.99)
