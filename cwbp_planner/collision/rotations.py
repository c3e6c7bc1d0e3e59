"""SO(3) helpers and the orientation convention of every gradient in this package.

Orientation derivatives are taken with respect to a small rotation vector ``ω`` [rad]
applied on the **left** (world frame): ``R ← exp([ω]×) R``. A gradient ``g = ∂α/∂ω`` (3,)
therefore gives ``dα = g · ω`` and, for a rotation that depends on parameters ``θ``,
``∂α/∂θ = g · vee(∂R/∂θ Rᵀ)``. `rotation_matrix_gradient` turns ``g`` into the gradient with
respect to the nine entries of ``R`` that a tape (CasADi) can chain: ``½ [g]× R``, the
tangent-space representative, exact for any ``R(θ)`` that stays on SO(3).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "exp_so3",
    "random_rotations",
    "rotation_matrix_gradient",
    "skew",
]


def skew(v: np.ndarray) -> np.ndarray:
    """``[v]×`` (..., 3, 3) for ``v`` (..., 3), so that ``[v]× w = v × w``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation matrices (..., 3, 3) for rotation vectors ``w`` (..., 3)."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    k = skew(w)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * k + b * (k @ k)


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` rotation matrices (n, 3, 3) drawn uniformly (Haar) from unit quaternions."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def rotation_matrix_gradient(g_omega: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``∂α/∂R`` (..., 3, 3) from the left rotation-vector gradient ``g_omega`` (..., 3).

    ``⟨½ [g]× R, [ω]× R⟩ = g · ω`` for every ``ω``: chaining it through ``∂R/∂θ`` of a
    rotation-valued ``R(θ)`` gives the exact ``∂α/∂θ``.
    """
    return 0.5 * skew(g_omega) @ np.asarray(rotation, dtype=float)
