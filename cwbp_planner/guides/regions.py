"""Free-space regions for Stages 1-2: where they come from, padding by link radii (paper
§IV-A), Chebyshev centres and projection; the region search is in `cwbp_planner.guides.grid`.

**Source** (`GuideConfig.regions`, `guide_polytopes`): ``"registry"`` takes the testbed
file's hand-written regions (padded below); ``"computed"`` grows IRIS regions from the
obstacles, already padded (`cwbp_planner.guides.iris`); ``"auto"`` takes the hand-written
regions of the frame groups the file gives any for and computes the others, so a testbed
written with obstacles only plans as it is and hand-written regions override.

**Padding.** A frame carries a ball of radius ``FRAME_PADDING[frame]``; a region face is
moved inwards by that radius when a ball centred in the (so far padded) region could
reach an obstacle, the floor or the outside of the domain beyond it (`blocked_faces`, LP
witnesses). Faces that cut through free space (between two overlapping regions) stay where
they are, and so do faces that carry one of the frame's contact surfaces (the frame
touches them by design).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import linprog, minimize

from cwbp_gym.errors import CwbpError
from cwbp_gym.registry import FRAME_GROUPS, FreeRegion, Testbed
from cwbp_gym.registry import Sequence as ContactSequence

#: Where a guide's free regions come from (see the module docstring).
RegionSource = Literal["auto", "registry", "computed"]
REGION_SOURCES: tuple[str, ...] = ("auto", "registry", "computed")

#: Padding [m] of blocked region faces per planning frame (the Stage-2 proxy radii,
#: trimmed for the feet whose sole frame sits at the bottom of the foot).
FRAME_PADDING: dict[str, float] = {
    "torso": 0.12,
    "left_palm": 0.05,
    "right_palm": 0.05,
    "left_knee": 0.06,
    "right_knee": 0.06,
    "left_foot": 0.03,
    "right_foot": 0.03,
}


@dataclass(frozen=True)
class Polytope:
    """``A x ≤ b`` (A with unit rows) for one frame: a padded free region."""

    name: str
    A: np.ndarray  # (k, 3)
    b: np.ndarray  # (k,) [m]

    def contains(self, x: np.ndarray, tol: float = 1e-7) -> bool:
        return bool(np.all(self.A @ x <= self.b + tol))

    def violation(self, x: np.ndarray) -> float:
        """Largest ``A x − b`` [m], clipped at 0."""
        return float(max(0.0, (self.A @ x - self.b).max()))


Blocker = tuple[np.ndarray, np.ndarray, np.ndarray | None]  # A, b, vertices (None: unbounded)
_BLOCKED: dict[tuple, np.ndarray] = {}  # (testbed, hash, region, radius) -> faces


def _blockers(testbed: Testbed) -> list[Blocker]:
    """Obstacles, the floor ``z ≤ 0`` and the six half-spaces outside the domain box."""
    lo, hi = (np.asarray(v, float) for v in testbed.domain)
    out: list[Blocker] = [
        (np.asarray(o.A, float), np.asarray(o.b, float), np.asarray(o.vertices))
        for o in testbed.obstacles
    ]
    out.append((np.array([[0.0, 0.0, 1.0]]), np.array([0.0]), None))
    for k in range(3):
        e = np.eye(3)[k]
        out += [(e[None], np.array([lo[k]]), None), (-e[None], np.array([-hi[k]]), None)]
    return out


def _witness(
    A: np.ndarray, b: np.ndarray, bc: np.ndarray, r: float, blocker: Blocker, box: np.ndarray
) -> np.ndarray | None:
    """A point of ``blocker`` (1 µm deep) within ∞-norm distance ``r`` of a centre in
    ``A c ≤ bc``, as little beyond the faces ``A x ≤ b`` as possible; None if there is
    none. ``box`` (2, 3) bounds the centres (a quick rejection test)."""
    Ao, bo, verts = blocker
    if verts is not None and (
        np.any(verts.min(0) > box[1] + r) or np.any(verts.max(0) < box[0] - r)
    ):
        return None  # bounding boxes apart
    if verts is None and np.sum(np.minimum(Ao[0] * (box[0] - r), Ao[0] * (box[1] + r))) >= bo[0]:
        return None  # the half-space misses the box
    # Variables (c, x, s): A c ≤ b, x in the blocker 1 µm deep, |c − x|_∞ ≤ r, and
    # s ≥ A x − b, s ≥ 0 (how far x lies beyond each face); minimise Σ s.
    k, m = len(A), len(Ao)
    I = np.eye(3)
    rows = np.block([
        [A, np.zeros((k, 3)), np.zeros((k, k))],
        [np.zeros((m, 3)), Ao, np.zeros((m, k))],
        [I, -I, np.zeros((3, k))],
        [-I, I, np.zeros((3, k))],
        [np.zeros((k, 3)), A, -np.eye(k)],
    ])  # fmt: skip
    rhs = np.concatenate([bc, bo - 1e-6 * np.linalg.norm(Ao, axis=1), np.full(6, r), b])
    cost = np.concatenate([np.zeros(6), np.ones(k)])
    bounds = [(None, None)] * 6 + [(0.0, None)] * k
    res = linprog(cost, A_ub=rows, b_ub=rhs, bounds=bounds, method="highs")
    return res.x[3:6] if res.status == 0 else None


def _normalised(region: FreeRegion) -> tuple[np.ndarray, np.ndarray]:
    A = np.asarray(region.A, float)
    norms = np.linalg.norm(A, axis=1)
    return A / norms[:, None], np.asarray(region.b, float) / norms


def blocked_faces(region: FreeRegion, radius: float, blockers: list[Blocker]) -> np.ndarray:
    """Which faces (k,) of ``region`` to pad by ``radius`` [m] so that no ball centred in
    the padded region meets a blocker. Starting from none: while a blocker point lies
    within reach (``_witness``, ∞-norm: conservative), pad the face it lies furthest
    beyond (of equals, the smallest face: the least volume lost)."""
    A, b = _normalised(region)
    area = _face_areas(A, b, np.asarray(region.vertices, float))
    verts = np.asarray(region.vertices, float)
    box = (
        np.stack([verts.min(0), verts.max(0)])
        if len(verts)
        else np.array([[-np.inf] * 3, [np.inf] * 3])
    )
    padded = np.zeros(len(b), dtype=bool)
    while True:
        new = np.zeros(len(b), dtype=bool)
        for blocker in blockers:
            x = _witness(A, b, b - radius * padded, radius, blocker, box)
            if x is None:
                continue
            beyond = np.where(padded, -np.inf, np.round(A @ x - b, 6))
            if beyond.max() > 0:
                ties = np.flatnonzero(beyond == beyond.max())
                new[ties[np.argmin(area[ties])]] = True
        if not new.any():
            return padded
        padded |= new


def _face_areas(A: np.ndarray, b: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Area [m²] of each face of ``A x ≤ b`` from the polytope's vertices (0 if unknown)."""
    from scipy.spatial import ConvexHull, QhullError

    out = np.zeros(len(b))
    for k in range(len(b)):
        on = verts[np.abs(verts @ A[k] - b[k]) < 1e-6] if len(verts) else verts
        if len(on) < 3:
            continue
        u = np.linalg.svd(on - on.mean(0))[2][:2]  # in-plane axes
        try:
            out[k] = ConvexHull((on - on.mean(0)) @ u.T).volume
        except QhullError:
            pass
    return out


def pad_region(
    region: FreeRegion,
    radius: float,
    contact_planes: list[tuple[np.ndarray, float]],
    blocked: np.ndarray | None = None,
) -> Polytope:
    """Shrink ``region`` by ``radius`` [m] on its ``blocked`` faces (all if None) except
    those carrying a contact surface (``contact_planes``: outward normal n and offset c,
    n·x = c on the surface)."""
    A, b = _normalised(region)
    pad = np.full(len(b), radius)
    if blocked is not None:
        pad[~blocked] = 0.0
    for n, c in contact_planes:
        pad[(A @ n > 1 - 1e-9) & (np.abs(b - c) < 1e-6)] = 0.0
    return Polytope(region.name, A, b - pad)


def frame_polytopes(testbed: Testbed, frame: str, contact_surfaces: list[str]) -> list[Polytope]:
    """The padded free regions ``frame`` may use in ``testbed`` (blocked faces cached per
    testbed definition and radius)."""
    planes = []
    for name in contact_surfaces:
        s = testbed.surfaces[name]
        n = -np.asarray(s.normal, float)  # outward normal of the region face = into obstacle
        planes.append((n, float(n @ s.vertices[0])))
    radius = FRAME_PADDING[frame]
    out = []
    for r in testbed.regions_for(frame):
        key = (testbed.name, testbed.definition_hash, r.name, radius)
        if key not in _BLOCKED:
            _BLOCKED[key] = blocked_faces(r, radius, _blockers(testbed))
        out.append(pad_region(r, radius, planes, _BLOCKED[key]))
    return out


def guide_polytopes(
    testbed: Testbed,
    sequence: ContactSequence,
    base_xy: Sequence[float],
    frames: Sequence[str],
    surfaces: dict[str, list[str]],
    source: RegionSource,
) -> dict[str, list[Polytope]]:
    """The padded free regions of each frame of ``frames`` for ``sequence`` on ``testbed``
    from ``base_xy`` (2,) [m], taken from ``source``; ``surfaces[frame]``: the contact
    surfaces the frame touches in the sequence (their faces stay unpadded)."""
    if source not in REGION_SOURCES:
        raise CwbpError(f"unknown region source {source!r}; valid: {list(REGION_SOURCES)}")
    written = {g for r in testbed.regions for g in r.groups}
    if source == "registry":
        missing = sorted({g for g in FRAME_GROUPS if g not in written} & _groups(frames))
        if missing:
            raise CwbpError(
                f"{testbed.path}: [regions] no hand-written region for frame group(s) "
                f"{missing}; plan with regions 'auto' or 'computed' (IRIS from the obstacles)"
            )
        computed: list[str] = []
    else:
        computed = [g for g in FRAME_GROUPS if source == "computed" or g not in written]
    out: dict[str, list[Polytope]] = {}
    if computed:
        from cwbp_planner.guides.iris import computed_polytopes

        out = computed_polytopes(testbed, sequence, base_xy, frames, surfaces, computed)
    for f in frames:
        if f not in out:
            out[f] = frame_polytopes(testbed, f, surfaces[f])
    return out


def _groups(frames: Sequence[str]) -> set[str]:
    """Frame groups with a member in ``frames``."""
    return {g for g, members in FRAME_GROUPS.items() if set(members) & set(frames)}


def chebyshev_centre(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Centre and radius of the largest ball in ``A x ≤ b`` (None if empty)."""
    norms = np.linalg.norm(A, axis=1)
    res = linprog(
        c=[0, 0, 0, -1.0],
        A_ub=np.column_stack([A, norms]),
        b_ub=b,
        bounds=[(None, None)] * 3 + [(0, None)],
        method="highs",
    )
    if res.status != 0:
        return None
    return res.x[:3], float(res.x[3])


def project(polys: list[Polytope], x: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """The point nearest ``x`` in the union of ``polys``, ``margin`` [m] inside if it fits."""
    x = np.asarray(x, float)
    best, dist = x, np.inf
    for p in polys:
        if p.violation(x) <= 1e-9 and margin == 0.0:
            return x
        cheb = chebyshev_centre(p.A, p.b)
        if cheb is None:
            continue
        m = min(margin, 0.5 * cheb[1])
        cons = {
            "type": "ineq",
            "fun": lambda y, p=p, m=m: p.b - m - p.A @ y,
            "jac": lambda y, p=p: -p.A,
        }
        res = minimize(
            lambda y: float(np.sum((y - x) ** 2)),
            cheb[0],
            jac=lambda y: 2 * (y - x),
            constraints=[cons],
            method="SLSQP",
        )
        d = float(np.linalg.norm(res.x - x))
        if d < dist:
            best, dist = res.x, d
    return best
