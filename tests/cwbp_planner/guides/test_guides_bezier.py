"""Bezier evaluation and derivatives (cwbp_gym.bezier) against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from cwbp_gym import bezier


def _curve(seed: int = 0, segments: int = 3, degree: int = 7) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 2.0, segments))])
    return rng.normal(size=(segments, degree + 1, 3)), times


@pytest.mark.parametrize("order", [1, 2, 3])
def test_derivatives_match_central_differences(order: int) -> None:
    cp, times = _curve()
    h = 1e-4
    for s in range(len(times) - 1):  # strictly inside each segment
        t = np.linspace(times[s], times[s + 1], 9)[1:-1]
        lo = bezier.evaluate(cp, times, t - h, order - 1)
        hi = bezier.evaluate(cp, times, t + h, order - 1)
        fd = (hi - lo) / (2 * h)
        exact = bezier.evaluate(cp, times, t, order)
        assert np.allclose(exact, fd, rtol=1e-5, atol=1e-5 * (1 + np.abs(exact).max()))


def test_end_points_and_convex_hull() -> None:
    cp, times = _curve(1, segments=1)
    assert np.allclose(bezier.evaluate(cp, times, times[0]), cp[0, 0])
    assert np.allclose(bezier.evaluate(cp, times, times[-1]), cp[0, -1])
    # End velocity: d (P_d - P_{d-1}) / T.
    d, T = cp.shape[1] - 1, times[1] - times[0]
    assert np.allclose(bezier.evaluate(cp, times, times[0], 1), d * (cp[0, 1] - cp[0, 0]) / T)
    # Every point of the curve lies in the hull's bounding box of its control points.
    pts = bezier.evaluate(cp, times, np.linspace(times[0], times[-1], 200))
    assert np.all(pts >= cp[0].min(0) - 1e-12) and np.all(pts <= cp[0].max(0) + 1e-12)


def test_bernstein_partition_of_unity_and_clamping() -> None:
    s = np.linspace(0.0, 1.0, 11)
    assert np.allclose(bezier.bernstein(7, s).sum(axis=1), 1.0)
    cp, times = _curve(2)
    assert np.allclose(bezier.evaluate(cp, times, times[-1] + 5.0), cp[-1, -1])
    assert np.allclose(bezier.evaluate(cp, times, times[0] - 5.0), cp[0, 0])
