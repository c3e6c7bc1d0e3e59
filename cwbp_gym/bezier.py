"""Bezier curves: evaluation and derivatives of piecewise curves (Bernstein basis).

A segment of degree ``d`` with control points ``P`` (d + 1, 3) over ``[t0, t1]``:
``p(t) = Σ_i B_i^d(s) P_i`` with ``s = (t - t0) / (t1 - t0)``. Its derivative is the
degree d-1 curve with control points ``d (P_{i+1} - P_i) / (t1 - t0)``; every curve
lies in the convex hull of its control points.
"""

from __future__ import annotations

from math import comb

import numpy as np


def bernstein(degree: int, s: np.ndarray) -> np.ndarray:
    """Bernstein basis (len(s), degree + 1) at parameters ``s`` in [0, 1]."""
    s = np.atleast_1d(np.asarray(s, dtype=float))[:, None]
    i = np.arange(degree + 1)[None, :]
    coeff = np.array([comb(degree, k) for k in range(degree + 1)])[None, :]
    return coeff * s**i * (1.0 - s) ** (degree - i)


def derivative_points(points: np.ndarray, duration: float) -> np.ndarray:
    """Control points (d, 3) of the time derivative of a segment of ``duration`` [s]."""
    d = points.shape[0] - 1
    return d * np.diff(points, axis=0) / duration


def evaluate_segment(
    points: np.ndarray, duration: float, s: np.ndarray, order: int = 0
) -> np.ndarray:
    """``order``-th time derivative (len(s), 3) of one segment at parameters ``s``."""
    for _ in range(order):
        points = derivative_points(points, duration)
    return bernstein(points.shape[0] - 1, s) @ points


def evaluate(
    control_points: np.ndarray, segment_times: np.ndarray, t: np.ndarray | float, order: int = 0
) -> np.ndarray:
    """Piecewise curve ``(S, d+1, 3)`` over ``segment_times`` (S + 1,) [s] at times ``t``;
    returns (len(t), 3) (times outside are clamped to the ends)."""
    t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), segment_times[0], segment_times[-1])
    seg = np.clip(np.searchsorted(segment_times, t, side="right") - 1, 0, len(segment_times) - 2)
    out = np.empty((len(t), control_points.shape[2]))
    for k in np.unique(seg):
        mask = seg == k
        dur = segment_times[k + 1] - segment_times[k]
        s = (t[mask] - segment_times[k]) / dur
        out[mask] = evaluate_segment(control_points[k], dur, s, order)
    return out
