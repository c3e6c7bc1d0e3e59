"""CasADi callback exposing α*(β) for a set of collision pairs, with its exact Jacobian.

``ProximityCallback(name, shapes, pairs)`` is a ``casadi.Function`` of two column vectors

* ``positions`` (3B, 1): body ``k``'s origin [m] in rows ``3k .. 3k+2``;
* ``rotations`` (9B, 1): body ``k``'s body-to-world ``R`` as ``vec(R)`` (column-major, what
  ``casadi.vec`` / ``reshape(R, 9, 1)`` give) in rows ``9k .. 9k+8``;

returning ``alpha`` (P, 1). As in the paper (§IV-B), ``eval`` solves every pair and caches
the primal-dual solution (α*, contact point, dual force) keyed by the inputs; the Jacobian
function (``has_jacobian``/``get_jacobian``) reuses it and only re-solves for new inputs.
The Jacobian is sparse: ``∂α_k/∂positions`` has the 6 entries of the pair's bodies and
``∂α_k/∂rotations`` the 9 entries of each non-sphere body, ``½ [∂α/∂ω]× R`` (exact for any
``R(θ)`` on SO(3); see `cwbp_planner.collision.rotations`). There are no second derivatives:
use IPOPT with ``hessian_approximation = "limited-memory"``. Keep a reference to the
callback object for as long as a CasADi expression uses it.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from cwbp_planner.collision.gradients import Proximity
from cwbp_planner.collision.pairs import PairSet
from cwbp_planner.collision.primitives import Shape

__all__ = ["ProximityCallback"]


def _unpack(pair_set: PairSet, pos: ca.DM, rot: ca.DM) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(pos, dtype=float).reshape(pair_set.n_bodies, 3)
    r = np.asarray(rot, dtype=float).reshape(pair_set.n_bodies, 3, 3).transpose(0, 2, 1)
    return p, r


def _ccs_position(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    order = np.lexsort((rows, cols))
    pos = np.empty_like(order)
    pos[order] = np.arange(order.size)
    return pos


class ProximityCallback(ca.Callback):
    """α*(positions, rotations) (P, 1) of ``pairs`` of ``shapes`` as a CasADi function."""

    def __init__(
        self,
        name: str,
        shapes: Sequence[Shape],
        pairs: Sequence[tuple[int, int]],
        opts: dict | None = None,
    ) -> None:
        ca.Callback.__init__(self)
        self.pair_set = PairSet(shapes, pairs)
        self._key: bytes | None = None
        self._result: Proximity | None = None
        self._rot: np.ndarray | None = None
        self._jac: _ProximityJacobian | None = None
        self.n_solves = 0  # proximity solves so far (cache misses), for diagnostics
        ps = self.pair_set
        rows_p, cols_p, rows_r, cols_r = ps.jacobian_structure()
        self.jac_sparsity = (
            ca.Sparsity.triplet(ps.n_pairs, 3 * ps.n_bodies, rows_p.tolist(), cols_p.tolist()),
            ca.Sparsity.triplet(ps.n_pairs, 9 * ps.n_bodies, rows_r.tolist(), cols_r.tolist()),
        )
        # Position of each (unique) triplet in CasADi's column-compressed order: (col, row).
        self.jac_nz = (_ccs_position(rows_p, cols_p), _ccs_position(rows_r, cols_r))
        self.construct(name, opts or {})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ("positions", "rotations")[i]

    def get_name_out(self, i: int) -> str:
        return "alpha"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense((3, 9)[i] * self.pair_set.n_bodies, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.pair_set.n_pairs, 1)

    def solve(self, pos: ca.DM, rot: ca.DM) -> tuple[Proximity, np.ndarray]:
        """Cached `PairSet.evaluate` for CasADi inputs; returns the result and rotations."""
        p, r = _unpack(self.pair_set, pos, rot)
        key = p.tobytes() + r.tobytes()
        if key != self._key:
            self._result = self.pair_set.evaluate(p, r)
            self._key, self._rot = key, r
            self.n_solves += 1
        assert self._result is not None and self._rot is not None
        return self._result, self._rot

    def eval(self, arg: list[ca.DM]) -> list[ca.DM]:
        res, _ = self.solve(arg[0], arg[1])
        return [ca.DM(res.alpha)]

    def has_jac_sparsity(self, oind: int, iind: int) -> bool:
        return True

    def get_jac_sparsity(self, oind: int, iind: int, symmetric: bool) -> ca.Sparsity:
        return self.jac_sparsity[iind]

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(
        self, name: str, inames: list[str], onames: list[str], opts: dict
    ) -> ca.Function:
        self._jac = _ProximityJacobian(name, self, inames, onames, opts)
        return self._jac


class _ProximityJacobian(ca.Callback):
    """Inputs ``(positions, rotations, alpha)``; outputs the two sparse Jacobian blocks."""

    def __init__(
        self,
        name: str,
        parent: ProximityCallback,
        inames: list[str],
        onames: list[str],
        opts: dict,
    ) -> None:
        ca.Callback.__init__(self)
        self._parent = parent
        self._inames, self._onames = list(inames), list(onames)
        self.construct(name, opts)

    def get_n_in(self) -> int:
        return 3

    def get_n_out(self) -> int:
        return 2

    def get_name_in(self, i: int) -> str:
        return self._inames[i]

    def get_name_out(self, i: int) -> str:
        return self._onames[i]

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        ps = self._parent.pair_set
        if i == 2:  # the nominal output: not used
            return ca.Sparsity(ps.n_pairs, 1)
        return ca.Sparsity.dense((3, 9)[i] * ps.n_bodies, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return self._parent.jac_sparsity[i]

    def eval(self, arg: list[ca.DM]) -> list[ca.DM]:
        res, rot = self._parent.solve(arg[0], arg[1])
        out = []
        parent = self._parent
        for sp, nz, vals in zip(
            parent.jac_sparsity,
            parent.jac_nz,
            parent.pair_set.jacobian_values(res, rot),
            strict=True,
        ):
            data = np.zeros(sp.nnz())
            data[nz] = vals
            out.append(ca.DM(sp, data))
        return out
