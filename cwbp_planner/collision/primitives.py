"""Convex primitives and poses for the DCOL proximity problem (paper §IV-B, eq. 7-8).

Every primitive is a compact convex set ``S`` in its body frame that contains the body origin
in its interior; ``S(α)`` is ``S`` scaled by ``α`` about that origin. With a pose
``(p, R)`` (``R`` maps body to world) a world point ``x`` lies in the posed, scaled shape
when its body coordinates ``y = Rᵀ (x - p)`` satisfy:

* `Sphere` (radius ``r``):            ``‖y‖ ≤ α r``
* `Capsule` (radius ``R``, cylinder length ``L``, axis body **z**, as in the paper's
  ``b̂_z = Q [0, 0, 1]ᵀ`` and in coal's ``Capsule(radius, L)``):
  ``‖y - γ e_z‖ ≤ α R`` for some ``|γ| ≤ α L / 2``
* `Ellipsoid` (matrix ``U``, typically the upper Cholesky factor of ``P = UᵀU``):
  ``‖U y‖ ≤ α``, i.e. ``yᵀ P y ≤ α²``
* `Box` (half extents ``h``) and `Polytope` (``A y ≤ b`` with ``b > 0``):  ``A y ≤ α b``

Lengths are in metres. All classes are frozen; arrays are stored read-only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import ClassVar

import numpy as np

from cwbp_planner.collision.errors import CollisionError

__all__ = ["Box", "Capsule", "Ellipsoid", "Polytope", "Pose", "Shape", "Sphere"]

_ROTATION_TOL = 1e-6  # max |RᵀR - I| entry accepted as a rotation


def _frozen_array(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise CollisionError(f"{what} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CollisionError(f"{what} must be finite, got {arr}")
    arr.setflags(write=False)
    return arr


def _positive(value: float, what: str, *, allow_zero: bool = False) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise CollisionError(f"{what} must be finite and {bound}, got {value!r}")
    return v


@dataclass(frozen=True)
class Pose:
    """Rigid pose of a body: ``position`` (3,) [m] and ``rotation`` (3, 3), body to world."""

    position: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        p = _frozen_array(self.position, (3,), "Pose.position")
        r = _frozen_array(self.rotation, (3, 3), "Pose.rotation")
        err = np.abs(r.T @ r - np.eye(3)).max()
        if err > _ROTATION_TOL or np.linalg.det(r) <= 0.0:
            raise CollisionError(
                f"Pose.rotation must be a proper rotation (|RᵀR - I| = {err:.2e}, "
                f"det = {np.linalg.det(r):.3f})"
            )
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "rotation", r)


@dataclass(frozen=True)
class Sphere:
    """Ball of ``radius`` [m] centred on the body origin."""

    radius: float
    kind: ClassVar[str] = "sphere"

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", _positive(self.radius, "Sphere.radius"))

    @property
    def size(self) -> float:
        """Bounding radius about the origin [m]."""
        return self.radius


@dataclass(frozen=True)
class Capsule:
    """Points within ``radius`` [m] of the segment ``[-L/2, L/2] e_z`` (``length`` = L [m])."""

    radius: float
    length: float
    kind: ClassVar[str] = "capsule"

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", _positive(self.radius, "Capsule.radius"))
        length = _positive(self.length, "Capsule.length", allow_zero=True)
        object.__setattr__(self, "length", length)

    @property
    def size(self) -> float:
        """Bounding radius about the origin [m]."""
        return self.radius + 0.5 * self.length


@dataclass(frozen=True)
class Ellipsoid:
    """``{y : ‖U y‖ ≤ 1}`` for an invertible (3, 3) ``U`` [1/m], e.g. the Cholesky factor."""

    U: np.ndarray
    kind: ClassVar[str] = "ellipsoid"

    def __post_init__(self) -> None:
        u = _frozen_array(self.U, (3, 3), "Ellipsoid.U")
        sv = np.linalg.svd(u, compute_uv=False)
        if sv[-1] <= 1e-12 * max(sv[0], 1e-300):
            raise CollisionError(f"Ellipsoid.U must be invertible, singular values {sv}")
        object.__setattr__(self, "U", u)

    @classmethod
    def from_semi_axes(cls, semi_axes: np.ndarray, rotation: np.ndarray | None = None) -> Ellipsoid:
        """Ellipsoid with ``semi_axes`` (3,) [m] along the columns of ``rotation`` (body frame)."""
        a = _frozen_array(semi_axes, (3,), "semi_axes")
        if np.any(a <= 0.0):
            raise CollisionError(f"semi_axes must be > 0, got {a}")
        v = np.eye(3) if rotation is None else _frozen_array(rotation, (3, 3), "rotation")
        p = v @ np.diag(a**-2.0) @ v.T
        return cls(np.linalg.cholesky(0.5 * (p + p.T)).T)

    @property
    def size(self) -> float:
        """Largest semi-axis [m]."""
        return float(1.0 / np.linalg.svd(self.U, compute_uv=False)[-1])


@dataclass(frozen=True)
class Box:
    """Axis-aligned box ``|y_i| ≤ half_extents_i`` [m] in the body frame."""

    half_extents: np.ndarray
    kind: ClassVar[str] = "polytope"

    def __post_init__(self) -> None:
        h = _frozen_array(self.half_extents, (3,), "Box.half_extents")
        if np.any(h <= 0.0):
            raise CollisionError(f"Box.half_extents must be > 0, got {h}")
        object.__setattr__(self, "half_extents", h)

    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A (6, 3), b (6,))`` with unit rows: the box is ``A y ≤ b``."""
        a = np.vstack([np.eye(3), -np.eye(3)])
        return a, np.concatenate([self.half_extents, self.half_extents])

    @property
    def size(self) -> float:
        """Bounding radius about the origin [m]."""
        return float(np.linalg.norm(self.half_extents))


@dataclass(frozen=True)
class Polytope:
    """Bounded convex polytope ``A y ≤ b`` (``A`` (m, 3), ``b`` (m,) [m], ``b > 0``).

    Rows are normalised to unit length on construction; ``b > 0`` puts the origin strictly
    inside, which the scaling about the origin needs. Raises `CollisionError` otherwise.
    """

    A: np.ndarray
    b: np.ndarray
    kind: ClassVar[str] = "polytope"

    def __post_init__(self) -> None:
        a = np.array(self.A, dtype=float)
        if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 4:
            raise CollisionError(f"Polytope.A must be (m >= 4, 3), got {a.shape}")
        b = _frozen_array(self.b, (a.shape[0],), "Polytope.b")
        norms = np.linalg.norm(a, axis=1)
        if not np.all(np.isfinite(a)) or np.any(norms <= 0.0):
            raise CollisionError("Polytope.A rows must be finite and non-zero")
        if np.any(b <= 0.0):
            raise CollisionError("Polytope.b must be > 0 (the body origin strictly inside)")
        a, b = a / norms[:, None], b / norms
        _check_bounded(a, b)
        a.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "A", a)
        object.__setattr__(self, "b", b)

    @classmethod
    def from_vertices(cls, points: np.ndarray) -> Polytope:
        """Convex hull of ``points`` (k, 3) [m] in the body frame; it must contain the origin."""
        from scipy.spatial import ConvexHull

        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 4:
            raise CollisionError(
                f"Polytope.from_vertices needs (k >= 4, 3) points, got {pts.shape}"
            )
        eq = np.unique(np.round(ConvexHull(pts).equations, 12), axis=0)  # merge coplanar facets
        return cls(eq[:, :3], -eq[:, 3])

    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A (m, 3), b (m,))`` with unit rows."""
        return self.A, self.b

    @cached_property
    def vertices(self) -> np.ndarray:
        """Vertices (k, 3) [m], by half-space intersection about the interior origin."""
        from scipy.spatial import HalfspaceIntersection

        hs = HalfspaceIntersection(np.hstack([self.A, -self.b[:, None]]), np.zeros(3))
        v = np.unique(np.round(hs.intersections, 12), axis=0)
        v.setflags(write=False)
        return v

    @property
    def size(self) -> float:
        """Largest face distance from the origin [m] (a scale for conditioning)."""
        return float(self.b.max())


def _check_bounded(a: np.ndarray, b: np.ndarray) -> None:
    """Raise unless ``{A y ≤ b}`` is bounded (its recession cone ``A y ≤ 0`` is ``{0}``)."""
    from scipy.optimize import linprog

    for direction in np.vstack([np.eye(3), -np.eye(3)]):
        res = linprog(-direction, A_ub=a, b_ub=b, bounds=[(None, None)] * 3, method="highs")
        if res.status != 0:
            raise CollisionError(f"Polytope is unbounded along {direction} (A y ≤ b)")


Shape = Sphere | Capsule | Ellipsoid | Box | Polytope
