"""Free-space regions for Stage 1: padding by link radii, the region graph, and the search
that picks each frame's region sequence in a phase (paper §IV-A).

A frame's region path in a phase is the shortest chain of pairwise-overlapping regions
(its group's, padded) from its start to its end position, scored by the straight-line
length through a waypoint in each overlap (the overlap's Chebyshev centre). Phase time is
split over the path's regions in proportion to the length inside each.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from cwbp_gym.errors import PlanInfeasible
from cwbp_gym.registry import FreeRegion, Testbed

#: Padding [m] of non-contact region faces per planning frame (the Stage-2 proxy radii,
#: trimmed for the feet whose sole frame sits at the bottom of the foot).
FRAME_PADDING: dict[str, float] = {
    "torso": 0.12, "left_palm": 0.05, "right_palm": 0.05,
    "left_knee": 0.06, "right_knee": 0.06, "left_foot": 0.03, "right_foot": 0.03,
}  # fmt: skip


@dataclass(frozen=True)
class Polytope:
    """``A x ≤ b`` (A with unit rows) for one frame: a padded free region."""

    name: str
    A: np.ndarray  # (k, 3)
    b: np.ndarray  # (k,) [m]

    def contains(self, x: np.ndarray, tol: float = 1e-7) -> bool:
        return bool(np.all(self.A @ x <= self.b + tol))

    def violation(self, x: np.ndarray) -> float:
        return float(max(0.0, (self.A @ x - self.b).max()))


def pad_region(
    region: FreeRegion, radius: float, contact_planes: list[tuple[np.ndarray, float]]
) -> Polytope:
    """Shrink ``region`` by ``radius`` except on faces that carry one of the frame's contact
    surfaces (``contact_planes``: (outward normal n, offset c) with n·x = c on the surface)."""  # fmt: skip
    A = np.asarray(region.A, float)
    norms = np.linalg.norm(A, axis=1)
    A, b = A / norms[:, None], np.asarray(region.b, float) / norms
    pad = np.full(len(b), radius)
    for n, c in contact_planes:
        same = (A @ n > 1 - 1e-9) & (np.abs(b - c) < 1e-6)
        pad[same] = 0.0
    return Polytope(region.name, A, b - pad)


def chebyshev_centre(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Centre and radius of the largest ball in ``A x ≤ b`` (None if empty)."""
    norms = np.linalg.norm(A, axis=1)
    res = linprog(c=[0, 0, 0, -1.0], A_ub=np.column_stack([A, norms]), b_ub=b,
                  bounds=[(None, None)] * 3 + [(0, None)], method="highs")  # fmt: skip
    if res.status != 0:
        return None
    return res.x[:3], float(res.x[3])


def _overlap(p: Polytope, q: Polytope) -> np.ndarray | None:
    c = chebyshev_centre(np.vstack([p.A, q.A]), np.concatenate([p.b, q.b]))
    return None if c is None or c[1] < 1e-4 else c[0]


def _closest(polys: list[Polytope], x: np.ndarray) -> int:
    return int(np.argmin([p.violation(x) for p in polys]))


def region_path(
    polys: list[Polytope], start: np.ndarray, end: np.ndarray
) -> tuple[list[int], list[float], list[np.ndarray]]:
    """The region chain from ``start`` to ``end``: region indices, the path length [m] in
    each, and the polyline (start, overlap waypoints, end). Dijkstra over region overlaps,
    waypoints at the overlaps' Chebyshev centres."""  # fmt: skip
    start, end = np.asarray(start, float), np.asarray(end, float)
    i0, i1 = _closest(polys, start), _closest(polys, end)
    if i0 == i1:
        return [i0], [float(np.linalg.norm(end - start))], [start, end]
    waypoint = {}
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
            w = _overlap(polys[i], polys[j])
            if w is not None:
                waypoint[i, j] = waypoint[j, i] = w
    # State: (region, entry point); edge cost: distance from entry point to the next overlap.
    best = {i0: 0.0}
    heap = [(0.0, i0, tuple(start), (i0,))]
    while heap:
        cost, i, entry, path = heapq.heappop(heap)
        if i == i1:
            pts = [np.asarray(start)] + [
                waypoint[a, b] for a, b in zip(path, path[1:], strict=False)
            ]
            pts.append(np.asarray(end))
            lengths = [float(np.linalg.norm(b - a)) for a, b in zip(pts, pts[1:], strict=False)]
            return list(path), lengths, pts
        for (a, j), w in waypoint.items():
            if a != i or j in path:
                continue
            c = cost + float(np.linalg.norm(w - np.asarray(entry)))
            if c < best.get(j, np.inf):
                best[j] = c
                heapq.heappush(heap, (c, j, tuple(w), (*path, j)))
    raise PlanInfeasible(
        f"no chain of free regions joins {np.round(start, 3)} to {np.round(end, 3)} "
        f"(regions {[p.name for p in polys]})", stage="stage1")  # fmt: skip


def frame_polytopes(testbed: Testbed, frame: str, contact_surfaces: list[str]) -> list[Polytope]:
    """The padded free regions ``frame`` may use in ``testbed``."""
    planes = []
    for name in contact_surfaces:
        s = testbed.surfaces[name]
        n = -np.asarray(s.normal, float)  # outward normal of the region face = into obstacle
        planes.append((n, float(n @ s.vertices[0])))
    return [pad_region(r, FRAME_PADDING[frame], planes) for r in testbed.regions_for(frame)]
