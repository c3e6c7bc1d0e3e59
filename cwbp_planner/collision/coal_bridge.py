"""The same primitives as coal geometries, for reference distances and for Stage 3.

`to_coal` builds the coal geometry of a primitive scaled by ``scale`` about its origin and
the rotation from our body frame to the geometry's frame (identity except for ellipsoids,
which coal stores axis-aligned). Capsules map to ``coal.Capsule(radius, length)`` (both
along body z), boxes to ``coal.Box`` (full side lengths), polytopes to ``coal.Convex``
from their vertices (half-space intersection about the interior origin).
"""

from __future__ import annotations

import coal
import numpy as np

from cwbp_planner.collision.errors import CollisionError
from cwbp_planner.collision.primitives import Box, Capsule, Ellipsoid, Polytope, Pose, Shape, Sphere

__all__ = ["coal_distance", "to_coal"]


def to_coal(shape: Shape, scale: float = 1.0) -> tuple[coal.CollisionGeometry, np.ndarray]:
    """``(geometry, R_local)``: coal geometry of ``shape`` scaled by ``scale`` and the
    rotation (3, 3) of its frame in our body frame (world rotation = ``R_body @ R_local``)."""
    if scale <= 0.0:
        raise CollisionError(f"to_coal: scale must be > 0, got {scale}")
    local = np.eye(3)
    if isinstance(shape, Sphere):
        return coal.Sphere(scale * shape.radius), local
    if isinstance(shape, Capsule):
        return coal.Capsule(scale * shape.radius, scale * shape.length), local
    if isinstance(shape, Box):
        return coal.Box(*(2.0 * scale * shape.half_extents)), local
    if isinstance(shape, Ellipsoid):
        p = shape.U.T @ shape.U
        w, v = np.linalg.eigh(0.5 * (p + p.T))
        if np.linalg.det(v) < 0.0:
            v[:, 0] = -v[:, 0]
        return coal.Ellipsoid(*(scale / np.sqrt(w))), v
    if isinstance(shape, Polytope):
        pts = coal.StdVec_Vec3s()
        for vertex in scale * shape.vertices:
            pts.append(vertex)
        return coal.Convex.convexHull(pts, False, ""), local
    raise CollisionError(f"to_coal: unsupported shape {type(shape).__name__}")


def coal_distance(
    shape_a: Shape,
    pose_a: Pose,
    shape_b: Shape,
    pose_b: Pose,
    *,
    scale: float = 1.0,
    request: coal.DistanceRequest | None = None,
) -> float:
    """coal's signed distance [m] (negative: penetration) of the two shapes scaled by ``scale``."""
    if request is None:
        request = coal.DistanceRequest()
        request.enable_signed_distance = True
        request.gjk_tolerance = 1e-10
        request.epa_tolerance = 1e-10
    ga, la = to_coal(shape_a, scale)
    gb, lb = to_coal(shape_b, scale)
    ta = coal.Transform3s(pose_a.rotation @ la, pose_a.position)
    tb = coal.Transform3s(pose_b.rotation @ lb, pose_b.position)
    return float(coal.distance(ga, ta, gb, tb, request, coal.DistanceResult()))
