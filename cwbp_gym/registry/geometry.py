"""Convex geometry for the registry, in plain numpy (no LP solver in the core install).

Polytopes are H-representations ``A x <= b`` with ``A`` (k, 3) and ``b`` (k,) [m];
polygons are vertex arrays (n, 2) or (n, 3) [m], counter-clockwise about their normal.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

TOL = 1e-6  # [m] geometric tolerance of every check here


def rpy_to_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """Rotation (3, 3) of roll-pitch-yaw angles [rad]: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def box_local_vertices(size: np.ndarray) -> np.ndarray:
    """The 8 corners (8, 3) of a box of full extents ``size`` (3,) centred at the origin."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return 0.5 * signs * np.asarray(size, dtype=float)


def prism_local_vertices(profile: np.ndarray, length: float) -> np.ndarray:
    """Vertices (2n, 3) of the prism of ``profile`` (n, 2) in local (y, z), extruded along
    local x over ``[-length/2, length/2]``."""
    n = len(profile)
    lo = np.column_stack([np.full(n, -length / 2.0), profile])
    hi = np.column_stack([np.full(n, length / 2.0), profile])
    return np.vstack([lo, hi])


def hull_halfspaces(vertices: np.ndarray, interior: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """H-representation of the convex hull of ``vertices`` (m, 3) by brute-force facet search
    (fine for the few vertices of a box or prism). ``interior`` (3,) is any interior point."""
    rows: list[np.ndarray] = []
    scale = np.ptp(vertices, axis=0).max()
    for i, j, k in combinations(range(len(vertices)), 3):
        n = np.cross(vertices[j] - vertices[i], vertices[k] - vertices[i])
        if np.linalg.norm(n) < TOL * scale:
            continue
        n = n / np.linalg.norm(n)
        if n @ (interior - vertices[i]) > 0:
            n = -n
        d = vertices @ n - n @ vertices[i]
        if d.max() <= TOL * scale and not any(np.allclose(n, r[:3], atol=1e-9) for r in rows):
            rows.append(np.append(n, n @ vertices[i]))
    h = np.array(rows)
    return h[:, :3], h[:, 3]


def polytope_vertices(a: np.ndarray, b: np.ndarray, tol: float = TOL) -> np.ndarray:
    """Vertices (m, 3) of ``{x : A x <= b}`` by enumerating plane triples (k <= ~20 rows).
    Empty result: the set is empty (or unbounded without vertices)."""
    idx = np.array(list(combinations(range(len(a)), 3)))
    if len(idx) == 0:
        return np.zeros((0, 3))
    m = a[idx]  # (t, 3, 3)
    ok = np.abs(np.linalg.det(m)) > 1e-10
    x = np.linalg.solve(m[ok], b[idx[ok]][..., None])[..., 0]  # (t', 3)
    feasible = np.all(x @ a.T <= b + tol, axis=1)
    pts = x[feasible]
    if len(pts) == 0:
        return pts
    return np.unique(np.round(pts, 9), axis=0)


def interiors_intersect(
    a1: np.ndarray, b1: np.ndarray, a2: np.ndarray, b2: np.ndarray, depth: float = 1e-4
) -> bool:
    """Whether two bounded polytopes share more than a ``depth`` [m]-thin boundary layer
    (touching faces do not count)."""
    shrink1 = b1 - depth * np.linalg.norm(a1, axis=1)
    shrink2 = b2 - depth * np.linalg.norm(a2, axis=1)
    return len(polytope_vertices(np.vstack([a1, a2]), np.concatenate([shrink1, shrink2]))) > 0


def touching(
    a1: np.ndarray, b1: np.ndarray, a2: np.ndarray, b2: np.ndarray, gap: float = 1e-4
) -> bool:
    """Whether two bounded polytopes meet or are at most about ``gap`` [m] apart (each is
    grown by ``gap`` along its face normals): faces resting on each other count."""
    grow1 = b1 + gap * np.linalg.norm(a1, axis=1)
    grow2 = b2 + gap * np.linalg.norm(a2, axis=1)
    return len(polytope_vertices(np.vstack([a1, a2]), np.concatenate([grow1, grow2]))) > 0


def has_interior(vertices: np.ndarray) -> bool:
    """Whether a vertex set (m, 3) spans a solid (its affine hull is 3-dimensional)."""
    if len(vertices) < 4:
        return False
    sv = np.linalg.svd(vertices - vertices.mean(axis=0), compute_uv=False)
    return bool(sv[-1] > 1e-6)


def boxed_vertices(a: np.ndarray, b: np.ndarray, big: float = 1e3) -> tuple[np.ndarray, bool]:
    """Vertices (m, 3) of ``{A x <= b}`` clipped to a ``big`` [m] box, and whether the set is
    bounded (no vertex on that box)."""
    box_a = np.vstack([np.eye(3), -np.eye(3)])
    v = polytope_vertices(np.vstack([a, box_a]), np.concatenate([b, np.full(6, big)]))
    return v, bool(len(v) == 0 or np.abs(v).max() < big * (1 - 1e-9))


def polygon_is_convex(p: np.ndarray) -> bool:
    """Whether the 2D polygon ``p`` (n, 2), in either orientation, is strictly convex and
    simple (no repeated or collinear vertices, total turning of one revolution)."""
    if len(p) < 3:
        return False
    e = np.roll(p, -1, axis=0) - p
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    scale = max(float(np.ptp(p, axis=0).max()), TOL) ** 2
    if np.any(np.abs(cross) <= 1e-9 * scale):
        return False
    if not (np.all(cross > 0) or np.all(cross < 0)):
        return False
    angles = np.arctan2(e[:, 1], e[:, 0])
    turn = np.angle(np.exp(1j * (np.roll(angles, -1) - angles))).sum()
    return bool(abs(abs(turn) - 2 * np.pi) < 1e-6)


def polygon_area(p: np.ndarray) -> float:
    """Signed area [m^2] of a 2D polygon (n, 2) (positive when counter-clockwise)."""
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """Orthonormal in-plane axes (2, 3) ``(u, v)`` with ``u x v = normal``."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, normal)
    u /= np.linalg.norm(u)
    return np.array([u, np.cross(normal, u)])


def polygon_plane(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Best-fit plane of a 3D polygon (n, 3): (centroid (3,), unit normal (3,) following the
    vertex order's right-hand rule, largest off-plane residual [m])."""
    c = vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(vertices - c)
    n = vt[2]
    area_vec = np.cross(vertices, np.roll(vertices, -1, axis=0)).sum(axis=0)
    if n @ area_vec < 0:
        n = -n
    return c, n, float(np.abs((vertices - c) @ n).max())


def order_ccw(vertices: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``vertices`` (n, 3) of a convex planar polygon ordered counter-clockwise about ``normal``."""
    uv = (vertices - vertices.mean(axis=0)) @ plane_basis(normal).T
    return vertices[np.argsort(np.arctan2(uv[:, 1], uv[:, 0]))]


def face_polygon(
    a: np.ndarray, b: np.ndarray, vertices: np.ndarray, normal: np.ndarray
) -> np.ndarray | None:
    """The face (n, 3, counter-clockwise) of polytope ``(A, b)`` with vertices (m, 3) whose
    outward normal is ``normal``; None if it has no such face."""
    rows = np.flatnonzero(
        np.linalg.norm(a / np.linalg.norm(a, axis=1)[:, None] - normal, axis=1) < 1e-6
    )
    if len(rows) == 0:
        return None
    i = rows[0]
    on = np.abs(vertices @ a[i] - b[i]) <= TOL * np.linalg.norm(a[i])
    return order_ccw(vertices[on], normal) if on.sum() >= 3 else None


def polygon_distance(point: np.ndarray, vertices: np.ndarray, normal: np.ndarray) -> float:
    """Euclidean distance [m] from ``point`` (3,) to a convex polygon (n, 3, counter-clockwise
    about ``normal``): zero on the polygon."""
    basis = plane_basis(normal)
    off = float((point - vertices[0]) @ normal)
    q = (point - vertices[0]) @ basis.T
    p = (vertices - vertices[0]) @ basis.T
    e = np.roll(p, -1, axis=0) - p
    outside = e[:, 0] * (q[1] - p[:, 1]) - e[:, 1] * (q[0] - p[:, 0]) < 0
    if not outside.any():
        return abs(off)
    t = np.clip(np.einsum("ij,ij->i", q - p, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
    d_in = np.linalg.norm(p + t[:, None] * e - q, axis=1).min()
    return float(np.hypot(off, d_in))
