"""Free regions computed by IRIS (Deits & Tedrake 2015; paper §IV-A) from a testbed's
obstacles, for the frame groups whose regions the testbed file does not write by hand.

**Space.** A frame group's regions hold the centre of the group's padding ball
(``FRAME_PADDING``, one radius r per group): every obstacle face is moved outwards by r
and every face of the domain box (intersected with the ground ``z ≥ 0``) inwards by r —
a superset of the obstacles' Minkowski sum with the ball, so a region is free for the
whole ball. Faces carrying one of the group's contact surfaces in the sequence are not
moved (the frame touches them by design; `cwbp_planner.guides.regions` does the same to
hand-written regions).

**Seeds.** The points the sequence needs, in time order: every frame's start-pose
position, then its estimate at each phase end (contact targets, goals, anchor estimates;
`cwbp_planner.guides.schedule`), a seed on a contact surface moved ``SEED_OFFSET`` along
its normal. Then, between two consecutive points of a frame, the points (``PATH_STEP``
apart) of the shortest free path on a roadmap of the padded space
(`cwbp_planner.guides.roadmap`): where the frame will go, e.g. just over a sill rather than
through the middle of the opening. A point inside a region already computed, or inside a
padded obstacle, seeds nothing. Should two consecutive points still not be joined by a
chain of overlapping regions (the region graph of `cwbp_planner.guides.grid`), the free,
uncovered roadmap node nearest the segment between them seeds the next region. At most
``MAX_REGIONS`` regions per group.

**IRIS.** `pydrake.geometry.optimization.Iris` with drake's default iteration limits,
``require_sample_point_is_contained`` on (a region contains its seed), redundant rows
dropped (`HPolyhedron.ReduceInequalities`).

**Cache.** Each region is cached by (testbed definition hash, padding radius, unpadded
faces, seed, IRIS settings, drake version): in-process always, and on disk under
``$CWBP_IRIS_CACHE`` when set (one ``.npz`` per region; the key is the file name, so an
entry never goes stale).

**Cost** (this 2-core machine, shared): one IRIS call 7-9 ms on average (Hole 7.9,
Obstructed Hole 9.3, Tilted Stairs 7.0 ms; 4-18 ms); all regions of a sequence, roadmaps
included, 0.2-0.6 s cold, about 0.5 s with every region cached (schedules, roadmap
queries, overlap tests); the sequences need 1-7 regions per group.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import itertools
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cwbp_gym.registry import FRAME_GROUPS, Testbed
from cwbp_gym.registry import Sequence as ContactSequence
from cwbp_planner.guides.regions import FRAME_PADDING, Polytope, chebyshev_centre
from cwbp_planner.guides.roadmap import Roadmap, build_roadmap

#: [m] how far a seed on a contact surface moves along the surface normal: IRIS needs a
#: seed off the obstacle boundary; 1 mm keeps the region's face at the surface.
SEED_OFFSET = 1e-3
#: [m] spacing of the points along a roadmap path tested for a seed: finer than the
#: thinnest free passage of the shipped testbeds once padded (the obstructions' 5 cm).
PATH_STEP = 0.02
#: Regions per frame group at most: the shipped testbeds' sequences need 1-7; more means
#: a free space the sequence's points do not connect (the region search then says so).
MAX_REGIONS = 16
#: [m] Chebyshev radius above which two regions overlap (an edge of the region graph),
#: the region search's own threshold (`cwbp_planner.guides.grid`).
OVERLAP_RADIUS = 1e-3
#: Environment variable naming the on-disk region cache folder (unset: in-process only).
CACHE_ENV = "CWBP_IRIS_CACHE"

Halfspaces = tuple[np.ndarray, np.ndarray]  # A (k, 3) with unit rows, b (k,) [m]


@dataclass(frozen=True)
class GroupSpace:
    """The space of a frame group's padding-ball centre in a testbed: padded obstacles and
    the padded domain, each ``A x ≤ b`` (unit rows); ``key`` identifies it for the cache."""

    group: str
    radius: float  # [m]
    obstacles: tuple[Halfspaces, ...]
    domain: Halfspaces
    contact_planes: tuple[tuple[np.ndarray, float], ...]  # (normal n (3,), n·x on the surface)
    key: str

    def free(self, x: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether each point of ``x`` (n, 3) [m] lies in the domain and ``margin`` [m]
        outside every padded obstacle: (n,) bool."""
        x = np.atleast_2d(x)
        A, b = self.domain
        ok = np.all(x @ A.T <= b + 1e-9, axis=1)
        for Ao, bo in self.obstacles:
            ok &= (x @ Ao.T - bo).max(axis=1) > margin
        return ok


@dataclass
class RegionTimings:
    """IRIS wall times [s] of the regions computed (not read from a cache) in a process."""

    seconds: list[float] = field(default_factory=list)

    def per_region_ms(self) -> float:
        """Mean wall time per computed region [ms] (nan before any)."""
        return 1e3 * float(np.mean(self.seconds)) if self.seconds else float("nan")


#: Wall times of the IRIS calls of this process, per testbed name.
TIMINGS: dict[str, RegionTimings] = {}
_REGIONS: dict[str, Halfspaces] = {}  # cache key -> region
_ROADMAPS: dict[str, Roadmap] = {}  # GroupSpace.key -> its roadmap


def group_space(testbed: Testbed, group: str, surfaces: Iterable[str]) -> GroupSpace:
    """The padded space of frame ``group`` in ``testbed`` whose faces carrying ``surfaces``
    (the group's contact surfaces in a sequence) stay unpadded."""
    r = FRAME_PADDING[FRAME_GROUPS[group][0]]  # left and right frames share one radius
    planes = []
    for name in sorted(set(surfaces)):
        s = testbed.surfaces[name]
        n = np.asarray(s.normal, float)
        planes.append((n, float(n @ s.vertices[0])))

    obstacles = []
    for o in testbed.obstacles:
        A, b = np.asarray(o.A, float), np.asarray(o.b, float)
        pad = np.full(len(b), r)
        for n, c in planes:  # an obstacle face's outward normal is the surface normal
            pad[(A @ n > 1 - 1e-9) & (np.abs(b - c) < 1e-6)] = 0.0
        obstacles.append((A, b + pad))
    lo, hi = (np.asarray(v, float).copy() for v in testbed.domain)
    lo[2] = max(lo[2], 0.0)  # the ground
    Ad = np.vstack([np.eye(3), -np.eye(3)])
    bd = np.concatenate([hi, -lo])
    # A domain face's outward normal points away from free space: a surface on it (the
    # floor under the feet) has the opposite normal.
    pad = np.full(6, r)
    for n, c in planes:
        pad[(Ad @ n < -1 + 1e-9) & (np.abs(bd + c) < 1e-6)] = 0.0
    domain = (Ad, bd - pad)
    key = hashlib.sha256(
        repr((testbed.definition_hash, group, r, [(n.tolist(), c) for n, c in planes])).encode()
    ).hexdigest()[:24]
    return GroupSpace(group, r, tuple(obstacles), domain, tuple(planes), key)


def _drake_version() -> str:
    return importlib.metadata.version("drake")


def iris_region(space: GroupSpace, seed: np.ndarray, testbed_name: str = "") -> Halfspaces:
    """The IRIS region (A (k, 3) unit rows, b (k,) [m]) of ``space`` grown from ``seed``
    (3,) [m], from the cache when there."""
    seed = np.asarray(seed, float)
    key = hashlib.sha256(
        f"{space.key}|{np.round(seed, 9).tolist()}|drake {_drake_version()}|contained".encode()
    ).hexdigest()[:32]
    if key in _REGIONS:
        return _REGIONS[key]
    folder = os.environ.get(CACHE_ENV)
    path = Path(folder) / f"iris-{key}.npz" if folder else None
    if path is not None and path.is_file():
        with np.load(path) as z:
            _REGIONS[key] = (z["A"], z["b"])
        return _REGIONS[key]
    from pydrake.geometry.optimization import HPolyhedron, Iris, IrisOptions

    t0 = time.perf_counter()
    options = IrisOptions()
    options.require_sample_point_is_contained = True
    region = Iris(
        [HPolyhedron(A, b) for A, b in space.obstacles],
        seed,
        HPolyhedron(*space.domain),
        options,
    ).ReduceInequalities()
    TIMINGS.setdefault(testbed_name, RegionTimings()).seconds.append(time.perf_counter() - t0)
    A, b = np.asarray(region.A(), float), np.asarray(region.b(), float)
    norms = np.linalg.norm(A, axis=1)
    _REGIONS[key] = (A / norms[:, None], b / norms)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, A=_REGIONS[key][0], b=_REGIONS[key][1])
        os.replace(tmp, path)
    return _REGIONS[key]


def seed_point(space: GroupSpace, x: np.ndarray) -> np.ndarray:
    """``x`` (3,) [m], moved ``SEED_OFFSET`` off each contact plane it lies on."""
    x = np.asarray(x, float).copy()
    for n, c in space.contact_planes:
        if abs(n @ x - c) < 1e-6:
            x += SEED_OFFSET * n
    return x


def _covered(regions: Sequence[Halfspaces], x: np.ndarray, tol: float = 1e-7) -> np.ndarray:
    """(len(regions), n) bool: point j of ``x`` (n, 3) lies in region i."""
    x = np.atleast_2d(x)
    if not regions:
        return np.zeros((0, len(x)), dtype=bool)
    return np.stack([np.all(x @ A.T <= b + tol, axis=1) for A, b in regions])


def _components(regions: Sequence[Halfspaces]) -> np.ndarray:
    """Connected-component label (len(regions),) of the overlap graph."""
    n = len(regions)
    label = np.arange(n)
    for i, j in itertools.combinations(range(n), 2):
        if label[i] == label[j]:
            continue
        A = np.vstack([regions[i][0], regions[j][0]])
        b = np.concatenate([regions[i][1], regions[j][1]])
        c = chebyshev_centre(A, b)
        if c is not None and c[1] > OVERLAP_RADIUS:
            label[label == label[j]] = label[i]
    return label


def _first_gap(
    regions: Sequence[Halfspaces], chains: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray] | None:
    """The first pair of consecutive points of a chain (each (m, 3) [m]) that no chain of
    overlapping regions joins; None if all are joined. A point no region covers is a gap."""
    label = _components(regions)
    for pts in chains:
        inside = _covered(regions, pts)
        for a, b in itertools.pairwise(range(len(pts))):
            la, lb = set(label[inside[:, a]].tolist()), set(label[inside[:, b]].tolist())
            if not la & lb:
                return pts[a], pts[b]
    return None


def _segment_distance(x: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance [m] of each point of ``x`` (n, 3) to the segment ``p``-``q``: (n,)."""
    d = q - p
    t = np.clip((x - p) @ d / max(float(d @ d), 1e-12), 0.0, 1.0)
    return np.linalg.norm(x - (p + t[:, None] * d), axis=1)


@dataclass(frozen=True)
class IrisRegion:
    """One computed region ``A x ≤ b`` (A (k, 3) unit rows, b (k,) [m]) and its seed (3,) [m]."""

    seed: np.ndarray
    A: np.ndarray
    b: np.ndarray


def group_regions(
    testbed: Testbed, space: GroupSpace, chains: Sequence[np.ndarray]
) -> list[IrisRegion]:
    """IRIS regions of ``space`` seeded at the points of ``chains`` (one (m, 3) [m] array
    per frame, in time order), then bridged until consecutive points are joined."""
    chains = [np.array([seed_point(space, x) for x in pts]) for pts in chains]
    # A point inside a padded obstacle (an anchor estimate Stage 1 projects into the
    # regions later) neither seeds nor needs joining: its neighbours are joined instead.
    chains = [pts[space.free(pts)] for pts in chains]
    seeds = _time_order(chains)
    out: list[IrisRegion] = []

    def grow(seed: np.ndarray) -> None:
        out.append(IrisRegion(seed, *iris_region(space, seed, testbed.name)))

    def uncovered(x: np.ndarray) -> bool:
        return bool(space.free(x)[0]) and not _covered([(r.A, r.b) for r in out], x).any()

    for s in seeds:
        if len(out) < MAX_REGIONS and uncovered(s):
            grow(s)
    for pts in chains:
        for p, q in itertools.pairwise(pts):
            if np.allclose(p, q):
                continue
            path = _roadmap(space).path(p, q)
            for x in _densify(path) if path is not None else []:
                if len(out) < MAX_REGIONS and uncovered(x):
                    grow(x)
    samples = None
    while len(out) < MAX_REGIONS:
        halfspaces = [(r.A, r.b) for r in out]
        gap = _first_gap(halfspaces, chains)
        if gap is None:
            break
        samples = _roadmap(space).nodes if samples is None else samples
        samples = samples[~_covered(halfspaces, samples).any(axis=0)]
        if not len(samples):
            break
        grow(samples[np.argmin(_segment_distance(samples, *gap))])
    return out


def _roadmap(space: GroupSpace) -> Roadmap:
    """The roadmap of ``space`` (built once per space key)."""
    if space.key not in _ROADMAPS:
        b = space.domain[1]  # rows +e_x, +e_y, +e_z, -e_x, -e_y, -e_z (`group_space`)
        _ROADMAPS[space.key] = build_roadmap(-b[3:], b[:3], space.obstacles, space.free)
    return _ROADMAPS[space.key]


def _densify(path: np.ndarray) -> np.ndarray:
    """Points (n, 3) [m] along the polyline ``path`` at most ``PATH_STEP`` apart."""
    out = [path[0]]
    for p, q in itertools.pairwise(path):
        k = max(1, int(np.ceil(np.linalg.norm(q - p) / PATH_STEP)))
        out += [p + (q - p) * t for t in np.arange(1, k + 1) / k]
    return np.asarray(out)


def _time_order(chains: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The points of all chains, the k-th point of every chain before any (k + 1)-th."""
    out = []
    for k in range(max((len(c) for c in chains), default=0)):
        out += [c[k] for c in chains if k < len(c)]
    return out


def computed_regions(
    testbed: Testbed,
    sequence: ContactSequence,
    base_xy: Sequence[float],
    frames: Sequence[str],
    surfaces: dict[str, list[str]],
    groups: Iterable[str] | None = None,
) -> dict[str, tuple[GroupSpace, list[IrisRegion]]]:
    """Per frame group of ``groups`` (default: all) with a member in ``frames``: its padded
    space and IRIS regions for ``sequence`` from ``base_xy`` (2,) [m];
    ``surfaces[frame]``: the frame's contact surfaces in the sequence."""
    from cwbp_planner.guides.schedule import frame_schedules

    schedules = frame_schedules(testbed, sequence, base_xy, frames)
    out = {}
    for group in groups if groups is not None else FRAME_GROUPS:
        members = [f for f in FRAME_GROUPS[group] if f in frames]
        if not members:
            continue
        space = group_space(testbed, group, [s for f in members for s in surfaces[f]])
        chains = [
            np.array([schedules[f].first_position(), *schedules[f].end_estimate]) for f in members
        ]
        out[group] = (space, group_regions(testbed, space, chains))
    return out


def computed_polytopes(
    testbed: Testbed,
    sequence: ContactSequence,
    base_xy: Sequence[float],
    frames: Sequence[str],
    surfaces: dict[str, list[str]],
    groups: Iterable[str] | None = None,
) -> dict[str, list[Polytope]]:
    """`computed_regions` as each frame's padded regions (use them as they are), named
    ``iris_<group>_<k>`` and shared by the frames of a group."""
    out: dict[str, list[Polytope]] = {}
    for group, (_, regions) in computed_regions(
        testbed, sequence, base_xy, frames, surfaces, groups
    ).items():
        polys = [Polytope(f"iris_{group}_{k}", r.A, r.b) for k, r in enumerate(regions)]
        out |= {f: polys for f in FRAME_GROUPS[group] if f in frames}
    return out
