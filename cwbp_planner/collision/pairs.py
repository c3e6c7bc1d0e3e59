"""A fixed set of bodies and collision pairs, evaluated in as few batched calls as possible.

Sphere/capsule pairs go through the closed-form kernel with per-pair radii and lengths, in
at most two calls (pairs with a sphere, oriented so the sphere is body b, and
capsule-capsule pairs); the remaining pairs are grouped by their shape objects and each
group is one batched SOCP. This is what the Stage-2 CasADi callback evaluates at every
IPOPT iterate. Body poses are ``positions`` (B, 3) [m] and ``rotations`` (B, 3, 3) body-to-world.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cwbp_planner.collision.capsules import capsule_proximity
from cwbp_planner.collision.conic import socp_proximity
from cwbp_planner.collision.errors import CollisionError
from cwbp_planner.collision.gradients import Proximity
from cwbp_planner.collision.primitives import Shape, Sphere
from cwbp_planner.collision.proximity import _check_shape, capsule_params, is_capsule_like
from cwbp_planner.collision.rotations import rotation_matrix_gradient

__all__ = ["PairSet"]


class PairSet:
    """Bodies ``shapes`` (B) and ``pairs`` (P) of body indices ``(i, j)``, ``i != j``."""

    def __init__(self, shapes: Sequence[Shape], pairs: Sequence[tuple[int, int]]) -> None:
        self.shapes = tuple(shapes)
        for k, shape in enumerate(self.shapes):
            _check_shape(shape, f"shapes[{k}]")
        idx = np.asarray(pairs, dtype=int).reshape(-1, 2)
        nb = len(self.shapes)
        if idx.shape[0] == 0 or idx.min() < 0 or idx.max() >= nb or np.any(idx[:, 0] == idx[:, 1]):
            raise CollisionError(
                f"pairs must be a non-empty list of (i, j), i != j, 0 <= i, j < {nb}; got {pairs!r}"
            )
        self.pairs = idx
        # Closed-form pairs in two kernel calls: with a sphere (oriented so that it is body
        # b: the kernel's segment fast path) and capsule-capsule (the parallelogram path).
        self._kernel_groups: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        caps = [k for k, (i, j) in enumerate(idx) if self._capsule(i) and self._capsule(j)]
        length = {k: capsule_params(self.shapes[k])[1] for k in set(idx[caps].ravel().tolist())}
        with_sphere = [k for k in caps if min(length[idx[k, 0]], length[idx[k, 1]]) == 0.0]
        both = [k for k in caps if k not in set(with_sphere)]
        for group in (with_sphere, both):
            if not group:
                continue
            k = np.asarray(group, dtype=int)
            swap = np.array([length[idx[g, 1]] > 0.0 for g in group])  # sphere first: swap
            order = np.where(swap[:, None], idx[k][:, ::-1], idx[k])
            self._kernel_groups.append((k, order, swap))
        groups: dict[tuple[int, int], list[int]] = {}
        cap_set = set(caps)
        for k, (i, j) in enumerate(idx):
            if k not in cap_set:
                key = (id(self.shapes[i]), id(self.shapes[j]))
                groups.setdefault(key, []).append(k)
        self._groups = [np.asarray(g, dtype=int) for g in groups.values()]
        # (radius, length) of every sphere/capsule body, for the kernel calls.
        self._params = np.array(
            [capsule_params(s) if is_capsule_like(s) else (np.nan, np.nan) for s in self.shapes]
        )
        # Bodies whose orientation matters (not spheres).
        self.oriented = np.array([not isinstance(s, Sphere) for s in self.shapes])

    def _capsule(self, i: int) -> bool:
        return is_capsule_like(self.shapes[i])

    @property
    def n_bodies(self) -> int:
        """Number of bodies B."""
        return len(self.shapes)

    @property
    def n_pairs(self) -> int:
        """Number of pairs P."""
        return self.pairs.shape[0]

    def evaluate(self, positions: np.ndarray, rotations: np.ndarray) -> Proximity:
        """α* (P,) with gradients for body ``positions`` (B, 3) and ``rotations`` (B, 3, 3)."""
        pos = np.asarray(positions, dtype=float).reshape(self.n_bodies, 3)
        rot = np.asarray(rotations, dtype=float).reshape(self.n_bodies, 3, 3)
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(rot))):
            raise CollisionError("PairSet.evaluate: poses must be finite")
        ia, ib = self.pairs[:, 0], self.pairs[:, 1]
        alpha = np.zeros(self.n_pairs)
        point = np.zeros((self.n_pairs, 3))
        force = np.zeros((self.n_pairs, 3))
        for k, order, swap in self._kernel_groups:
            oa, ob = order[:, 0], order[:, 1]
            r_a, l_a = self._params[oa].T
            r_b, l_b = self._params[ob].T
            res = capsule_proximity(
                pos[oa], rot[oa, :, 2], r_a, l_a, pos[ob], rot[ob, :, 2], r_b, l_b
            )
            alpha[k], point[k] = res.alpha, res.point
            force[k] = np.where(swap[:, None], -res.force, res.force)
        for k in self._groups:
            sa, sb = self.shapes[ia[k[0]]], self.shapes[ib[k[0]]]
            res = socp_proximity(sa, sb, pos[ia[k]], rot[ia[k]], pos[ib[k]], rot[ib[k]])
            alpha[k], point[k], force[k] = res.alpha, res.point, res.force
        return Proximity(alpha, point, force, pos[ia], pos[ib])

    def jacobian_structure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Nonzero pattern ``(rows_p, cols_p, rows_r, cols_r)`` of ``∂α/∂positions`` (P, 3B)
        and ``∂α/∂rotations`` (P, 9B), in the order of `jacobian_values`.

        ``rotations`` is each body's ``R`` flattened column-major (CasADi's ``vec(R)``).
        """
        ia, ib = self.pairs[:, 0], self.pairs[:, 1]
        rows_p = np.repeat(np.arange(self.n_pairs), 6)
        cols_p = np.concatenate([3 * ia[:, None] + np.arange(3), 3 * ib[:, None] + np.arange(3)], 1)
        mask = self.oriented[self.pairs]  # (P, 2): which of the two rotations matter
        bodies = self.pairs[mask]
        rows_r = np.repeat(np.nonzero(mask)[0], 9)
        cols_r = (9 * bodies[:, None] + np.arange(9)).ravel()
        return rows_p, cols_p.ravel(), rows_r, cols_r

    def jacobian_values(
        self, res: Proximity, rotations: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Values matching `jacobian_structure` from an `evaluate` result and its rotations."""
        rot = np.asarray(rotations, dtype=float).reshape(self.n_bodies, 3, 3)
        vals_p = np.concatenate([res.grad_pos_a, res.grad_pos_b], axis=1).ravel()
        ia, ib = self.pairs[:, 0], self.pairs[:, 1]
        dra = rotation_matrix_gradient(res.grad_rot_a, rot[ia])  # (P, 3, 3)
        drb = rotation_matrix_gradient(res.grad_rot_b, rot[ib])
        # Column-major flattening of each 3x3 block: transpose, then C-order ravel.
        fa, fb = np.swapaxes(dra, 1, 2).reshape(-1, 9), np.swapaxes(drb, 1, 2).reshape(-1, 9)
        return vals_p, np.stack([fa, fb], axis=1)[self.oriented[self.pairs]].ravel()
