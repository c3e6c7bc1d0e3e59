"""Pictures of a `KinematicGuide` inside its testbed: side (x-z), top (x-y) and front (y-z)
views; obstacles as the convex hulls of their projected vertices, frame paths as curves
and their control points as dots. Matplotlib with the Agg backend (no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cwbp_gym.registry import Testbed
from cwbp_planner.guides.types import KinematicGuide

COLOURS = {
    "torso": "tab:red", "left_palm": "tab:blue", "right_palm": "tab:cyan",
    "left_knee": "tab:green", "right_knee": "tab:olive",
    "left_foot": "tab:purple", "right_foot": "tab:pink",
}  # fmt: skip
VIEWS = (("side (x-z)", 0, 2), ("top (x-y)", 0, 1), ("front (y-z)", 1, 2))


def _hull(points: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull, QhullError

    try:
        return points[ConvexHull(points).vertices]
    except (QhullError, ValueError):
        return points


def plot_guide(
    testbed: Testbed,
    guide: KinematicGuide,
    path: str | Path,
    *,
    title: str = "",
    samples_per_segment: int = 30,
) -> None:
    """Write a PNG of ``guide``'s frame paths in ``testbed`` to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    T = guide.segment_times
    n = samples_per_segment
    t = np.concatenate([np.linspace(T[s], T[s + 1], n) for s in range(len(T) - 1)])
    lo, hi = (np.asarray(v, float) for v in testbed.domain)
    paths = {f: guide.evaluate(f, t) for f in guide.control_points}
    every = np.concatenate([p for p in paths.values()])
    box_lo = np.maximum(lo, every.min(0) - 0.4)
    box_hi = np.minimum(hi, every.max(0) + 0.4)
    fig, axes = plt.subplots(1, 3, figsize=(16, 6), constrained_layout=True)
    for ax, (name, i, j) in zip(axes, VIEWS, strict=True):
        for ob in testbed.obstacles:
            poly = _hull(np.asarray(ob.vertices)[:, [i, j]])
            ax.add_patch(Polygon(poly, closed=True, fc=ob.rgba[:3], alpha=0.35, ec="0.3", lw=0.8))
        if j == 2:
            ax.axhline(0.0, color="0.3", lw=1.0)
        for f, p in paths.items():
            cp = guide.control_points[f].reshape(-1, 3)
            c = COLOURS.get(f, "k")
            ax.plot(p[:, i], p[:, j], color=c, lw=1.6, label=f)
            ax.plot(cp[:, i], cp[:, j], ".", color=c, ms=3, alpha=0.6)
        ax.set_xlim(box_lo[i], box_hi[i])
        ax.set_ylim(box_lo[j], box_hi[j])
        ax.set_aspect("equal")
        ax.set_title(name)
        ax.set_xlabel("xyz"[i] + " [m]")
        ax.set_ylabel("xyz"[j] + " [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle(title or testbed.name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
