"""``proximity``: α* of paper eq. 6 for any pair of primitives, single or batched.

Dispatch: sphere/capsule pairs take the exact closed form of
`cwbp_planner.collision.capsules`; every other pair (ellipsoid, box, polytope involved)
takes the SOCP of `cwbp_planner.collision.conic`, solved by the batched interior-point
method and refined by Newton steps (relative accuracy ~1e-13, 1e-9 where a degenerate
pose stops the refinement). Gradients come with the value (`Proximity`).
"""

from __future__ import annotations

import numpy as np

from cwbp_planner.collision.capsules import capsule_proximity
from cwbp_planner.collision.conic import socp_proximity
from cwbp_planner.collision.errors import CollisionError
from cwbp_planner.collision.gradients import Proximity
from cwbp_planner.collision.primitives import (
    Box,
    Capsule,
    Ellipsoid,
    Polytope,
    Pose,
    Shape,
    Sphere,
)

__all__ = [
    "capsule_params",
    "is_capsule_like",
    "proximity",
    "proximity_and_gradient",
    "proximity_batch",
]

_SHAPES = (Sphere, Capsule, Ellipsoid, Box, Polytope)
_ROTATION_TOL = 1e-6


def is_capsule_like(shape: Shape) -> bool:
    """True for spheres and capsules (the closed-form path)."""
    return isinstance(shape, Sphere | Capsule)


def capsule_params(shape: Sphere | Capsule) -> tuple[float, float]:
    """``(radius, length)`` [m] of a sphere (length 0) or capsule."""
    return shape.radius, getattr(shape, "length", 0.0)


def _check_shape(shape: object, what: str) -> None:
    if not isinstance(shape, _SHAPES):
        names = ", ".join(s.__name__ for s in _SHAPES)
        raise CollisionError(f"{what} must be one of {names}, got {type(shape).__name__}")


def _check_poses(pos: np.ndarray, rot: np.ndarray, what: str, *, proper: bool) -> tuple:
    """Shapes and finiteness; with ``proper``, also that the rotations are rotations."""
    pos = np.asarray(pos, dtype=float)
    rot = np.asarray(rot, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or rot.shape != (pos.shape[0], 3, 3):
        raise CollisionError(
            f"{what}: positions must be (N, 3) and rotations (N, 3, 3), "
            f"got {pos.shape} and {rot.shape}"
        )
    if not np.isfinite(pos.sum() + rot.sum()):  # any nan/inf entry makes the sum non-finite
        raise CollisionError(f"{what}: poses must be finite")
    if proper:
        err = np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max(initial=0.0)
        if err > _ROTATION_TOL or np.any(np.linalg.det(rot) <= 0.0):
            raise CollisionError(f"{what}: rotations must be proper (max |RᵀR - I| = {err:.2e})")
    return pos, rot


def proximity_batch(
    shape_a: Shape,
    shape_b: Shape,
    pos_a: np.ndarray,
    rot_a: np.ndarray,
    pos_b: np.ndarray,
    rot_b: np.ndarray,
    *,
    gradient: bool = True,
) -> Proximity:
    """α* and gradients for ``N`` poses of one shape pair.

    Args:
        shape_a, shape_b: the primitives.
        pos_a, pos_b: (N, 3) body origins [m]. rot_a, rot_b: (N, 3, 3) body-to-world
            rotations (sphere/capsule pairs read only the axis ``R[:, 2]``).
        gradient: closed-form pairs skip the gradient when False (SOCP pairs always have it).

    Returns:
        `Proximity` with ``alpha`` (N,): ``> 1`` separated, ``<= 1`` touching or overlapping.
    """
    _check_shape(shape_a, "shape_a")
    _check_shape(shape_b, "shape_b")
    closed_form = is_capsule_like(shape_a) and is_capsule_like(shape_b)
    # The closed form reads only the axes R[:, 2] and checks that they are unit vectors.
    pos_a, rot_a = _check_poses(pos_a, rot_a, "pose_a", proper=not closed_form)
    pos_b, rot_b = _check_poses(pos_b, rot_b, "pose_b", proper=not closed_form)
    if pos_a.shape != pos_b.shape:
        raise CollisionError(f"pose_a and pose_b batch sizes differ: {pos_a.shape}, {pos_b.shape}")
    if closed_form:
        (r_a, l_a), (r_b, l_b) = capsule_params(shape_a), capsule_params(shape_b)
        return capsule_proximity(
            pos_a,
            rot_a[:, :, 2],
            r_a,
            l_a,
            pos_b,
            rot_b[:, :, 2],
            r_b,
            l_b,
            gradient=gradient,
            check_axes=True,
        )
    return socp_proximity(shape_a, shape_b, pos_a, rot_a, pos_b, rot_b)


def proximity_and_gradient(shape_a: Shape, pose_a: Pose, shape_b: Shape, pose_b: Pose) -> Proximity:
    """α* of one pair with its gradients (``alpha`` shape ``()``, gradients (3,))."""
    res = proximity_batch(
        shape_a,
        shape_b,
        pose_a.position[None],
        pose_a.rotation[None],
        pose_b.position[None],
        pose_b.rotation[None],
    )
    return res[0]


def proximity(shape_a: Shape, pose_a: Pose, shape_b: Shape, pose_b: Pose) -> float:
    """α*: the smallest uniform scaling of both shapes about their origins at which they touch.

    ``α* > 1``: separated; ``α* <= 1``: touching or overlapping; ``α* = 0``: coincident
    origins. Units: dimensionless.
    """
    res = proximity_batch(
        shape_a,
        shape_b,
        pose_a.position[None],
        pose_a.rotation[None],
        pose_b.position[None],
        pose_b.rotation[None],
        gradient=False,
    )
    return float(res.alpha[0])
