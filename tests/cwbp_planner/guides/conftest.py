"""Shared fixtures of the guide tests: guides planned once per session and cached."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_planner.guides.solve import GuideConfig, plan_guide
from cwbp_planner.guides.types import KinematicGuide

#: One sequence per testbed for CI (two where Stage 2 has work to do); all in slow tests.
CI_SEQUENCES = ("hole_step_on", "obstructed_right_step", "tilted_stairs_opposing_hand_foot")

_CACHE: dict[tuple, KinematicGuide] = {}


def planned(
    sequence: str,
    base_xy: tuple[float, float] | None = None,
    knee_style: str | None = None,
    **cfg: object,
) -> tuple[object, object, tuple[float, float], KinematicGuide]:
    """(testbed, sequence, base_xy, guide), planned once per argument set."""
    seq = load_sequence(sequence, knee_style=knee_style)
    tb = load_testbed(seq.testbed)
    xy = tuple(base_xy) if base_xy is not None else tuple(tb.start.base_xy)
    key = (sequence, xy, seq.knee_style, tuple(sorted(cfg.items())))
    if key not in _CACHE:
        _CACHE[key] = plan_guide(tb, seq, xy, GuideConfig(**cfg))  # type: ignore[arg-type]
    return tb, seq, xy, _CACHE[key]


@pytest.fixture(scope="session")
def plan() -> Callable[..., tuple]:
    return planned


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """``ci_sequence``: one sequence per testbed; ``any_sequence``: every sequence."""
    if "ci_sequence" in metafunc.fixturenames:
        metafunc.parametrize("ci_sequence", CI_SEQUENCES)
    if "any_sequence" in metafunc.fixturenames:
        from cwbp_gym.registry import list_sequences

        metafunc.parametrize("any_sequence", list_sequences())
