"""The shared segment grid of Stages 1-2 and its initial guess (paper §IV-A).

Every phase is cut into as many segments as the longest region chain of a frame moving in
it (the *dominant* frame), at times proportional to that frame's path length in each of its
regions (no segment shorter than ``min_fraction`` of the phase). Every other moving frame
switches region at the segment boundaries nearest its own length fractions. A frame's
initial guess runs along its chain's polyline (start, one waypoint per region overlap,
end), one leg per region with a smooth-step time law, so that every control point of the
guess lies in its segment's region.

**Region search.** A frame's chain from its start to its end estimate is a simple path in
the graph of overlapping padded regions; its waypoints (one in each overlap, kept
``WAYPOINT_MARGIN`` inside) minimise the polyline length. The shortest chain wins,
``REGION_PENALTY`` per extra region breaking near-ties.
"""

from __future__ import annotations

import itertools
from collections.abc import Set as AbstractSet
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from cwbp_gym.errors import PlanInfeasible
from cwbp_gym.robot.g1 import FOOT_FRAMES, KNEE_FRAMES
from cwbp_planner.guides.regions import FRAME_PADDING, Polytope, chebyshev_centre, project
from cwbp_planner.guides.schedule import FrameSchedule

WAYPOINT_MARGIN = 0.02  # [m] depth of a chain waypoint inside its overlap (at most)
REGION_PENALTY = 0.05  # [m] added to a chain's length per region after the first
#: [m] beyond a frame's padding: a region this near the other leg's standing foot is one
#: a moving foot or knee does not cross through (a foot is 0.076 m wide, a shin ~0.1 m).
STANCE_REACH = 0.05
MAX_CHAIN = 5  # longest region chain searched
MAX_CANDIDATES = 4  # chains (by a rough length) whose waypoints are optimised


@dataclass(frozen=True)
class Leg:
    """A moving frame in one phase: its polyline (m + 1, 3) [m] and the phase-relative
    index of the segment where each of its m legs starts (m,)."""

    points: np.ndarray
    first_segment: np.ndarray


@dataclass
class SegmentGrid:
    """Segment times (S + 1,) [s], the phase of each segment (S,), each frame's region
    index per segment (None where it is fixed) and its legs per moving phase."""

    times: np.ndarray
    phase_of: np.ndarray
    region: dict[str, list[int | None]]
    legs: dict[str, dict[int, Leg]]
    fixed_at: dict[str, dict[int, np.ndarray]]  # frame -> phase -> estimated position [m]

    def segments(self, phase: int) -> np.ndarray:
        return np.flatnonzero(self.phase_of == phase)

    def guess(self, frame: str, t: float) -> np.ndarray:
        """Initial-guess position (3,) [m] of ``frame`` at time ``t`` [s]."""
        s = int(
            np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.phase_of) - 1)
        )
        i = int(self.phase_of[s])
        if i in self.fixed_at[frame]:
            return self.fixed_at[frame][i]
        leg = self.legs[frame][i]
        segs = self.segments(i)
        starts = [*(self.times[segs[0] + leg.first_segment]), self.times[segs[-1] + 1]]
        j = int(np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 2))
        lam = np.clip((t - starts[j]) / (starts[j + 1] - starts[j]), 0.0, 1.0)
        lam = 3 * lam**2 - 2 * lam**3
        return leg.points[j] + lam * (leg.points[j + 1] - leg.points[j])


def _switches(lengths: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """First segment of each leg: leg ``j`` starts at the boundary nearest its cumulative
    length fraction, in increasing order, one segment at least per leg."""
    m, k = len(lengths), len(bounds) - 1
    frac = np.concatenate([[0.0], np.cumsum(lengths)]) / max(lengths.sum(), 1e-9)
    out = [0]
    for j in range(1, m):
        lo, hi = out[-1] + 1, k - (m - j)
        cand = np.arange(lo, hi + 1)
        out.append(int(cand[np.argmin(np.abs(bounds[cand] - frac[j]))]))
    return np.asarray(out)


def build_grid(
    schedules: dict[str, FrameSchedule],
    polys: dict[str, list[Polytope]],
    durations: list[float],
    min_fraction: float,
) -> SegmentGrid:
    """The grid of a sequence with phase ``durations`` [s] for the frames of ``schedules``."""
    times, phase_of = [0.0], []
    region: dict[str, list[int | None]] = {f: [] for f in schedules}
    legs: dict[str, dict[int, Leg]] = {f: {} for f in schedules}
    fixed_at: dict[str, dict[int, np.ndarray]] = {f: {} for f in schedules}
    for i, duration in enumerate(durations):
        paths = {}
        stance = {
            f: np.asarray(sch.contact[i])
            for f, sch in schedules.items()
            if f in FOOT_FRAMES and sch.contact[i] is not None
        }
        for f, sch in schedules.items():
            if sch.fixed[i]:
                fixed_at[f][i] = np.asarray(sch.start_estimate[i])
            else:
                paths[f] = region_path(
                    polys[f],
                    sch.start_estimate[i],
                    sch.end_estimate[i],
                    avoid=_stance_regions(f, polys[f], stance),
                )
        if not paths:
            k, frac = 1, np.array([1.0])
        else:
            dom = max(paths, key=lambda f: (len(paths[f][0]), sum(paths[f][1])))
            k = len(paths[dom][0])
            frac = np.maximum(np.asarray(paths[dom][1]), 1e-6)
            frac = np.maximum(frac / frac.sum(), min_fraction)
            frac /= frac.sum()
        bounds = np.concatenate([[0.0], np.cumsum(frac)])
        bounds[-1] = 1.0
        times += list(times[-1] + bounds[1:] * duration)
        phase_of += [i] * k
        for f in schedules:
            if f not in paths:
                region[f] += [None] * k
                continue
            chain, lengths, pts = paths[f]
            first = _switches(np.asarray(lengths), bounds)
            legs[f][i] = Leg(np.asarray(pts), first)
            edges = np.append(first, k)
            region[f] += [
                chain[j] for j in range(len(chain)) for _ in range(edges[j + 1] - edges[j])
            ]
    return SegmentGrid(np.asarray(times), np.asarray(phase_of), region, legs, fixed_at)


_OVERLAP_CACHE: dict[tuple, dict[tuple[int, int], Polytope]] = {}
_CENTRES: dict[str, np.ndarray] = {}


def _centre(p: Polytope) -> np.ndarray:
    key = p.name + p.A.tobytes().hex() + p.b.tobytes().hex()
    if key not in _CENTRES:
        _CENTRES[key] = chebyshev_centre(p.A, p.b)[0]
    return _CENTRES[key]


def _overlaps(polys: list[Polytope]) -> dict[tuple[int, int], Polytope]:
    """Overlaps of pairs of ``polys`` (cached), shrunk to keep waypoints inside."""
    key = tuple((p.name, p.A.tobytes(), p.b.tobytes()) for p in polys)
    if key in _OVERLAP_CACHE:
        return _OVERLAP_CACHE[key]
    out = {}
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
            A = np.vstack([polys[i].A, polys[j].A])
            b = np.concatenate([polys[i].b, polys[j].b])
            c = chebyshev_centre(A, b)
            if c is not None and c[1] > 1e-3:
                m = min(WAYPOINT_MARGIN, 0.5 * c[1])
                out[i, j] = out[j, i] = Polytope(f"{polys[i].name}&{polys[j].name}", A, b - m)
    _OVERLAP_CACHE[key] = out
    return out


def _waypoints(start, end, overlaps: list[Polytope]) -> tuple[np.ndarray, float]:
    """Waypoints (m, 3), one per overlap, minimising the polyline length; and that length."""
    m = len(overlaps)

    def length(w):
        pts = np.vstack([start, w.reshape(m, 3), end])
        return float(np.sum(np.sqrt(np.sum(np.diff(pts, axis=0) ** 2, axis=1) + 1e-8)))

    def grad(w):
        pts = np.vstack([start, w.reshape(m, 3), end])
        d = np.diff(pts, axis=0)
        u = d / np.sqrt(np.sum(d**2, axis=1) + 1e-8)[:, None]
        return (u[:-1] - u[1:]).ravel()

    w0 = np.concatenate([_centre(o) for o in overlaps])
    A = np.zeros((sum(len(o.b) for o in overlaps), 3 * m))
    r = 0
    for k, o in enumerate(overlaps):
        A[r : r + len(o.b), 3 * k : 3 * k + 3] = o.A
        r += len(o.b)
    b = np.concatenate([o.b for o in overlaps])
    cons = {"type": "ineq", "fun": lambda w: b - A @ w, "jac": lambda w: -A}
    res = minimize(
        length, w0, jac=grad, constraints=[cons], method="SLSQP", options={"maxiter": 200}
    )
    w = res.x if res.success else w0
    return w.reshape(m, 3), length(w)


def _stance_regions(frame: str, polys: list[Polytope], stance: dict[str, np.ndarray]) -> set[int]:
    """Indices of ``polys`` that a moving foot or knee should not pass through: those
    within ``STANCE_REACH`` [m] plus the frame's padding of the other leg's standing foot
    (``stance``: {foot frame: contact position (3,) [m]}). Stage 1 keeps frames apart from
    obstacles, not from each other: without this, obstructed_right_step's left foot and
    knee would cross the sill through the door's right side, over the right foot on it."""
    if frame not in (*FOOT_FRAMES, *KNEE_FRAMES):
        return set()
    side = frame.split("_")[0]
    reach = STANCE_REACH + FRAME_PADDING[frame]
    feet = [p for f, p in stance.items() if not f.startswith(side)]
    return {j for j, poly in enumerate(polys) if any(poly.violation(p) <= reach for p in feet)}


def region_path(
    polys: list[Polytope], start: np.ndarray, end: np.ndarray, avoid: AbstractSet[int] = frozenset()
) -> tuple[list[int], list[float], list[np.ndarray]]:
    """The region chain from ``start`` to ``end``: region indices, the path length [m] in
    each, and the polyline (start, one waypoint per overlap, end). Chains through a region
    of ``avoid`` other than their first and last are dropped while any other joins the two."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    viol0 = np.array([p.violation(start) for p in polys])
    viol1 = np.array([p.violation(end) for p in polys])
    firsts = np.flatnonzero(viol0 <= viol0.min() + 1e-7)
    lasts = set(np.flatnonzero(viol1 <= viol1.min() + 1e-7).tolist())
    overlaps = _overlaps(polys)
    chains: list[tuple[int, ...]] = []

    def dfs(path: tuple[int, ...]) -> None:
        if path[-1] in lasts:
            chains.append(path)
            return
        if len(path) < MAX_CHAIN:
            for j in range(len(polys)):
                if j not in path and (path[-1], j) in overlaps:
                    dfs((*path, j))

    for i in firsts:
        dfs((int(i),))

    def rough(chain):
        # Polyline length through the point of each overlap nearest the chord from start
        # to end (at the overlap's place along the chain), not through its Chebyshev
        # centre, which can sit anywhere along a long thin overlap (obstructed_right_step's
        # door-side regions span the whole domain in x): only MAX_CANDIDATES chains by
        # this length are optimised, so it has to rank the shortest one among them.
        m = len(chain) - 1
        pts = [start]
        for k, (a, b) in enumerate(itertools.pairwise(chain)):
            pts.append(project([overlaps[a, b]], start + (end - start) * (k + 1) / (m + 1)))
        pts.append(end)
        return sum(np.linalg.norm(q - p) for p, q in itertools.pairwise(pts))

    clear = [c for c in chains if not avoid.intersection(c[1:-1])]
    chains = sorted(clear or chains, key=lambda c: (rough(c), len(c)))[:MAX_CANDIDATES]
    best = None
    for chain in chains:
        ov = [overlaps[a, b] for a, b in itertools.pairwise(chain)]
        w, length = _waypoints(start, end, ov) if ov else (np.zeros((0, 3)), 0.0)
        score = (length if ov else float(np.linalg.norm(end - start))) + REGION_PENALTY * len(ov)
        if best is None or score < best[0]:
            best = (score, chain, w)
    if best is None:
        raise PlanInfeasible(
            f"no chain of free regions joins {np.round(start, 3)} to {np.round(end, 3)} "
            f"(regions {[p.name for p in polys]})",
            stage="stage1",
        )
    _, chain, w = best
    pts = [start, *w, end]
    lengths = [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(pts)]
    return list(chain), lengths, pts
