"""Gradients of α* by the envelope theorem, and the result type that carries them.

For ``min α  s.t.  x ∈ S_a(α), x ∈ S_b(α)`` each constraint depends on its body's pose only
through ``y_i = R_iᵀ (x - p_i)``. The envelope theorem on the Lagrangian ``L = α + Σ λ_iᵀ
g_i(y_i, α)`` at the primal-dual solution ``(x*, α*, λ*)`` gives ``∂α*/∂θ = ∂L/∂θ``; with
``f := ∂α*/∂p_b`` (3,) [1/m] (the dual "contact force", ``-R_a ∂g_aᵀλ_a = R_b ∂g_bᵀλ_b``
by stationarity in ``x``) every derivative is a wrench about the contact point:

    ∂α/∂p_a = -f            ∂α/∂ω_a = -(x* - p_a) × f
    ∂α/∂p_b = +f            ∂α/∂ω_b = +(x* - p_b) × f

with ``ω`` the left (world-frame) rotation vector of `cwbp_planner.collision.rotations`.
The four blocks sum to a zero net wrench: α is invariant under a common rigid motion.
Geometrically ``f = ν / (σ_a(ν) + σ_b(-ν))``: the outward normal ``ν`` of ``S_a`` at the
contact over the support function of the Minkowski difference ``S_a ⊕ (-S_b)``, whose
gauge at ``p_b - p_a`` is α*; Euler's relation for that degree-one homogeneous function
gives the check ``α* = f · (p_b - p_a)``.

The gradient exists wherever the contact point and multipliers are unique (strict
complementarity). At the measure-zero poses where they are not (a polytope's contact feature
changing, parallel faces or parallel capsules touching along a patch) α* is only
directionally differentiable and the returned gradient is that of the solution the solver
found (one element of the Clarke subdifferential). For coincident origins ``α* = 0`` and
the returned gradient is 0, the minimum-norm subgradient of the gauge at its apex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cwbp_planner.collision.errors import CollisionError

__all__ = ["Proximity"]


@dataclass(frozen=True)
class Proximity:
    """α* of one pair (``alpha`` shape ``()``) or of a batch (``alpha`` shape ``(N,)``).

    ``point`` (..., 3) [m] is the contact point ``x*`` of the scaled shapes and ``force``
    (..., 3) [1/m] is ``∂α*/∂p_b``; both are ``None`` when computed without gradients.
    ``pos_a``, ``pos_b`` (..., 3) [m] are the body origins the gradients refer to.
    """

    alpha: np.ndarray
    point: np.ndarray | None
    force: np.ndarray | None
    pos_a: np.ndarray
    pos_b: np.ndarray
    rot_a: np.ndarray | None = None  # ∂α/∂ω_a when the solver computed it directly
    rot_b: np.ndarray | None = None

    def _wrench(self) -> tuple[np.ndarray, np.ndarray]:
        if self.point is None or self.force is None:
            raise CollisionError("this Proximity was computed with gradient=False")
        return self.point, self.force

    @property
    def grad_pos_a(self) -> np.ndarray:
        """``∂α/∂p_a`` (..., 3) [1/m]."""
        return -self._wrench()[1]

    @property
    def grad_pos_b(self) -> np.ndarray:
        """``∂α/∂p_b`` (..., 3) [1/m]."""
        return self._wrench()[1].copy()

    @property
    def grad_rot_a(self) -> np.ndarray:
        """``∂α/∂ω_a`` (..., 3) [1/rad], left (world-frame) rotation vector."""
        x, f = self._wrench()
        return self.rot_a.copy() if self.rot_a is not None else -np.cross(x - self.pos_a, f)

    @property
    def grad_rot_b(self) -> np.ndarray:
        """``∂α/∂ω_b`` (..., 3) [1/rad], left (world-frame) rotation vector."""
        x, f = self._wrench()
        return self.rot_b.copy() if self.rot_b is not None else np.cross(x - self.pos_b, f)

    @property
    def gradient(self) -> np.ndarray:
        """All derivatives (..., 12) ordered ``[p_a, ω_a, p_b, ω_b]``."""
        f = self._wrench()[1]
        out = np.empty((*f.shape[:-1], 12))
        np.negative(f, out=out[..., 0:3])
        out[..., 3:6] = self.grad_rot_a
        out[..., 6:9] = f
        out[..., 9:12] = self.grad_rot_b
        return out

    def swapped(self) -> Proximity:
        """The same solution seen with the pair order reversed (``f → -f``)."""
        force = None if self.force is None else -self.force
        return Proximity(
            self.alpha, self.point, force, self.pos_b, self.pos_a, self.rot_b, self.rot_a
        )

    def __getitem__(self, index: int | slice | np.ndarray) -> Proximity:
        """Select pairs of a batch."""

        def pick(v: np.ndarray | None) -> np.ndarray | None:
            return None if v is None else v[index]

        return Proximity(
            self.alpha[index],
            pick(self.point),
            pick(self.force),
            self.pos_a[index],
            self.pos_b[index],
            pick(self.rot_a),
            pick(self.rot_b),
        )
