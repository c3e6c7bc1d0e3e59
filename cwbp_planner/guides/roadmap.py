"""Shortest free paths between two points among convex obstacles, on a probabilistic
roadmap (PRM) of quasi-random samples: where `cwbp_planner.guides.iris` seeds the regions
that join two points of a frame's path.

Nodes are the free points of a Halton sequence over the domain box (``NODES`` samples,
deterministic); each is joined to its ``NEIGHBOURS`` nearest nodes by the straight segments
that miss every obstacle (Cyrus-Beck clipping against ``A x ≤ b``). A query joins its two
end points to their nearest nodes the same way and runs Dijkstra on Euclidean lengths.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

Halfspaces = tuple[np.ndarray, np.ndarray]  # A (k, 3), b (k,) [m]

#: Halton samples over the domain box: 4096 put one every ~14 cm in the Hole's
#: 3.2 x 1.6 x 2.4 m domain, so the 0.46 m wide padded opening of a 0.70 m door holds
#: dozens of nodes.
NODES = 4096
#: Nearest nodes each node is joined to (the usual 2·e·log(n) ≈ 45 for n = 4096 is
#: denser than these convex scenes need: 16 left every Hole query connected).
NEIGHBOURS = 16
#: [m] obstacles grow by this much for edge tests: a segment touching an obstacle is not free.
EDGE_MARGIN = 1e-3


def segments_free(
    p: np.ndarray, q: np.ndarray, obstacles: Sequence[Halfspaces], margin: float = EDGE_MARGIN
) -> np.ndarray:
    """Whether each segment ``p[i]``-``q[i]`` ((n, 3) each [m]) misses every obstacle grown
    by ``margin`` [m]: (n,) bool. Segments whose bounding box misses an obstacle's are not
    clipped against it (most of a roadmap's edges)."""
    d = q - p
    lo, hi = np.minimum(p, q), np.maximum(p, q)
    free = np.ones(len(p), dtype=bool)
    for A, b in obstacles:
        box_lo, box_hi = _bounding_box(A, b + margin)
        near = np.flatnonzero(np.all((hi >= box_lo) & (lo <= box_hi), axis=1))
        num = (b + margin)[None, :] - p[near] @ A.T  # (n, k): a·(p + t d) ≤ b ⇔ t a·d ≤ num
        den = d[near] @ A.T
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = num / den
        t_hi = np.min(np.where(den > 0, ratio, np.inf), axis=1, initial=1.0)
        t_lo = np.max(np.where(den < 0, ratio, -np.inf), axis=1, initial=0.0)
        parallel_out = np.any((den == 0) & (num < 0), axis=1)  # parallel and outside a face
        free[near] &= parallel_out | (t_lo > t_hi)
    return free


def _bounding_box(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners (3,), (3,) [m] of the bounding box of the bounded polytope ``A x ≤ b``."""
    key = (A.tobytes(), b.tobytes())
    if key not in _BOXES:
        from cwbp_gym.registry.geometry import polytope_vertices

        v = polytope_vertices(A, b)
        _BOXES[key] = (v.min(axis=0), v.max(axis=0))
    return _BOXES[key]


_BOXES: dict[tuple[bytes, bytes], tuple[np.ndarray, np.ndarray]] = {}


def halton(n: int) -> np.ndarray:
    """The first ``n`` points (n, 3) of the Halton sequence in [0, 1)³ (bases 2, 3, 5),
    skipping the origin."""
    out = np.zeros((n, 3))
    for axis, base in enumerate((2, 3, 5)):
        i = np.arange(1, n + 1)
        f = 1.0
        while np.any(i > 0):
            f /= base
            out[:, axis] += f * (i % base)
            i //= base
    return out


@dataclass
class Roadmap:
    """Nodes (n, 3) [m] and the symmetric sparse graph of their free edges (lengths [m])."""

    nodes: np.ndarray
    graph: object  # scipy.sparse.csr_matrix (n, n)
    obstacles: tuple[Halfspaces, ...]

    def path(self, start: np.ndarray, end: np.ndarray) -> np.ndarray | None:
        """The shortest roadmap polyline (m, 3) [m] from ``start`` to ``end`` (both free),
        None when the roadmap does not join them."""
        import scipy.sparse as sp
        from scipy.sparse.csgraph import dijkstra

        start, end = np.asarray(start, float), np.asarray(end, float)
        if segments_free(start[None], end[None], self.obstacles)[0]:
            return np.stack([start, end])
        n = len(self.nodes)
        rows, cols, vals = [], [], []
        for k, x in ((n, start), (n + 1, end)):
            near = np.argsort(np.linalg.norm(self.nodes - x, axis=1))[:NEIGHBOURS]
            ok = segments_free(np.repeat(x[None], len(near), 0), self.nodes[near], self.obstacles)
            for j in near[ok]:
                length = float(np.linalg.norm(self.nodes[j] - x))
                rows += [k, j]
                cols += [j, k]
                vals += [length, length]
        extra = sp.csr_matrix((vals, (rows, cols)), shape=(n + 2, n + 2))
        big = sp.block_diag([self.graph, sp.csr_matrix((2, 2))]).tocsr() + extra
        dist, pred = dijkstra(big, indices=n, return_predecessors=True)
        if not np.isfinite(dist[n + 1]):
            return None
        order, k = [n + 1], n + 1
        while k != n:
            k = int(pred[k])
            order.append(k)
        pts = np.vstack([self.nodes, start, end])
        return pts[order[::-1]]


def build_roadmap(lo: np.ndarray, hi: np.ndarray, obstacles: Sequence[Halfspaces], free) -> Roadmap:
    """The roadmap of the box ``lo``-``hi`` (3,) [m] among ``obstacles``; ``free(x)`` ((n, 3)
    -> (n,) bool) says which samples are nodes."""
    from scipy.spatial import cKDTree

    pts = lo + halton(NODES) * (hi - lo)
    nodes = pts[free(pts)]
    _, idx = cKDTree(nodes).query(nodes, k=min(NEIGHBOURS + 1, len(nodes)))
    i = np.repeat(np.arange(len(nodes)), idx.shape[1] - 1)
    j = idx[:, 1:].ravel()
    ok = segments_free(nodes[i], nodes[j], obstacles)
    i, j = i[ok], j[ok]
    w = np.linalg.norm(nodes[i] - nodes[j], axis=1)
    return Roadmap(nodes, _symmetric(i, j, w, len(nodes)), tuple(obstacles))


def _symmetric(i: np.ndarray, j: np.ndarray, w: np.ndarray, n: int):
    """The symmetric (n, n) graph of edges (i, j) of length w [m], each undirected edge once
    (a pair found from both ends would otherwise sum its lengths)."""
    import scipy.sparse as sp

    a, b = np.minimum(i, j), np.maximum(i, j)
    key = a * n + b
    _, first = np.unique(key, return_index=True)
    a, b, w = a[first], b[first], w[first]
    return sp.csr_matrix((np.r_[w, w], (np.r_[a, b], np.r_[b, a])), shape=(n, n))
