"""Every sequence at its nominal start and the spawn-domain corners, with Stage 2 and the
ablations (slow: ``make test-slow``)."""

from __future__ import annotations

import pytest

from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_planner.guides.solve import check_guide

pytestmark = pytest.mark.slow


def test_every_sequence_at_start_and_spawn_corners(plan, any_sequence: str) -> None:
    tb = load_testbed(load_sequence(any_sequence).testbed)
    for xy in [tb.start.base_xy, *tb.spawn.corners()]:
        tb, seq, xy, guide = plan(any_sequence, base_xy=xy)
        r = check_guide(tb, seq, xy, guide, samples_per_segment=20)
        assert r.region <= 1e-6 and r.reach <= 1e-6 and r.contact <= 1e-9, (xy, r)
        assert r.alpha_control_points >= 1 - 1e-6, (xy, r)
        print(
            f"{any_sequence} {xy}: dense min alpha {r.alpha_dense:.4f}, "
            f"{sum(s.time for s in guide.stats.values()):.2f} s"
        )


@pytest.mark.parametrize("cfg", [{"stage2": False}, {"use_knees": False}])
def test_every_sequence_ablations(plan, any_sequence: str, cfg: dict) -> None:
    tb, seq, xy, guide = plan(any_sequence, **cfg)
    r = check_guide(tb, seq, xy, guide)
    assert r.region <= 1e-6 and r.reach <= 1e-6 and r.contact <= 1e-9, r
    if cfg.get("stage2", True):
        assert r.alpha_control_points >= 1 - 1e-6, r


def test_every_knee_style(plan, any_sequence: str) -> None:
    for style in load_sequence(any_sequence).knee_styles:
        tb, seq, xy, guide = plan(any_sequence, knee_style=style)
        r = check_guide(tb, seq, xy, guide)
        assert r.region <= 1e-6 and r.alpha_control_points >= 1 - 1e-6, (style, r)
