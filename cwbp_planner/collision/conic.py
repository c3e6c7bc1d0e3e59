"""The proximity problem (paper eq. 6) as a second-order cone program, for any shape pair.

Variables ``z = (x (3) [m], α, γ_a, γ_b)`` (a ``γ`` only for each capsule); cost ``α``;
each shape adds the cone rows of `cwbp_planner.collision.primitives` in the form
``s = h - G z ∈ K``:

* sphere:    ``(r α, p - x) ∈ Q⁴``
* capsule:   ``(R α, p + γ b - x) ∈ Q⁴``,  ``α L/2 ∓ γ ≥ 0``  (``b = R e_z``)
* ellipsoid: ``(α, U Rᵀ (p - x)) ∈ Q⁴``
* polytope:  ``α b - A Rᵀ (x - p) ≥ 0``

``α ≥ 0`` is implied by every shape. Each problem is first normalised: ``p_a → 0`` and
``d = p_b - p_a → κ d/‖d‖`` with ``κ = size_a + size_b``, so that ``α̂ = O(1)``; α* is
positively homogeneous of degree 1 in ``d`` and its gradient of degree 0, so
``α* = α̂ ‖d‖/κ``, ``x* = p_a + x̂ ‖d‖/κ`` and ``f`` is unchanged. The gradient comes from
the duals by the envelope theorem: ``f = ∂α/∂p_b = -G_{b,x}ᵀ λ_b`` (averaged with
``+G_{a,x}ᵀ λ_a``, equal at the optimum). Solved by `cwbp_planner.collision.socp` to a
duality gap of 1e-9 on ``α̂``, then refined by `cwbp_planner.collision.newton` to a KKT
residual of 1e-12 (α* to ~1e-13 relative; where a degenerate pose rejects the refinement, the
IPM's 1e-9). Cost: ~40-350 µs per pair batched (more faces, more rows), ~3-8 ms single.
"""

from __future__ import annotations

import numpy as np

from cwbp_planner.collision.gradients import Proximity
from cwbp_planner.collision.newton import newton_refine
from cwbp_planner.collision.primitives import Box, Capsule, Ellipsoid, Polytope, Shape, Sphere
from cwbp_planner.collision.socp import solve_socp

__all__ = ["conic_rows", "socp_proximity"]


def _n_gamma(shape: Shape) -> int:
    return int(isinstance(shape, Capsule) and shape.length > 0.0)


def conic_rows(
    shape: Shape, pos: np.ndarray, rot: np.ndarray, n_var: int, gamma_col: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows of one shape: ``(G_lp (N, l, n), h_lp (N, l), G_soc (N, 4k, n), h_soc (N, 4k))``.

    ``pos`` (N, 3), ``rot`` (N, 3, 3); ``n_var`` columns, ``α`` in column 3 and the capsule's
    ``γ`` in ``gamma_col``.
    """
    nb = pos.shape[0]
    g_lp, h_lp = np.zeros((nb, 0, n_var)), np.zeros((nb, 0))
    g_soc, h_soc = np.zeros((nb, 4, n_var)), np.zeros((nb, 4))
    if isinstance(shape, Sphere) or (isinstance(shape, Capsule) and shape.length == 0.0):
        g_soc[:, 0, 3] = -shape.radius
        g_soc[:, 1:, :3] = np.eye(3)
        h_soc[:, 1:] = pos
    elif isinstance(shape, Capsule):
        g_soc[:, 0, 3] = -shape.radius
        g_soc[:, 1:, :3] = np.eye(3)
        g_soc[:, 1:, gamma_col] = -rot[:, :, 2]
        h_soc[:, 1:] = pos
        g_lp = np.zeros((nb, 2, n_var))
        g_lp[:, :, 3] = -0.5 * shape.length
        g_lp[:, 0, gamma_col], g_lp[:, 1, gamma_col] = 1.0, -1.0
        h_lp = np.zeros((nb, 2))
    elif isinstance(shape, Ellipsoid):
        m = shape.U @ np.swapaxes(rot, 1, 2)  # U Rᵀ (N, 3, 3)
        g_soc[:, 0, 3] = -1.0
        g_soc[:, 1:, :3] = m
        h_soc[:, 1:] = np.einsum("nij,nj->ni", m, pos)
    elif isinstance(shape, Box | Polytope):
        a, b = shape.halfspaces()
        m = a @ np.swapaxes(rot, 1, 2)  # A Rᵀ (N, l, 3)
        g_lp = np.zeros((nb, a.shape[0], n_var))
        g_lp[:, :, :3] = m
        g_lp[:, :, 3] = -b
        h_lp = np.einsum("nij,nj->ni", m, pos)
        g_soc, h_soc = np.zeros((nb, 0, n_var)), np.zeros((nb, 0))
    else:  # pragma: no cover - guarded by the dispatcher
        raise TypeError(f"unsupported shape {type(shape).__name__}")
    return g_lp, h_lp, g_soc, h_soc


def normalised_problem(
    shape_a: Shape, shape_b: Shape, rot_a: np.ndarray, rot_b: np.ndarray, dhat: np.ndarray
) -> tuple:
    """The batched SOCP ``min α`` of ``N`` poses with shape a at the origin and shape b at
    ``dhat`` (N, 3) [the normalised offset]: ``(c, G (N, m, n), h (N, m), n_lp, n_soc,
    (shape a's LP rows, shape a's SOC rows))``."""
    ga = _n_gamma(shape_a)
    n_var = 4 + ga + _n_gamma(shape_b)
    rows_a = conic_rows(shape_a, np.zeros_like(dhat), rot_a, n_var, 4)
    rows_b = conic_rows(shape_b, dhat, rot_b, n_var, 4 + ga)
    g = np.concatenate([rows_a[0], rows_b[0], rows_a[2], rows_b[2]], axis=1)
    h = np.concatenate([rows_a[1], rows_b[1], rows_a[3], rows_b[3]], axis=1)
    n_lp = rows_a[0].shape[1] + rows_b[0].shape[1]
    n_soc = (rows_a[2].shape[1] + rows_b[2].shape[1]) // 4
    c = np.zeros(n_var)
    c[3] = 1.0
    return c, g, h, n_lp, n_soc, (rows_a[0].shape[1], rows_a[2].shape[1])


def socp_proximity(
    shape_a: Shape,
    shape_b: Shape,
    pos_a: np.ndarray,
    rot_a: np.ndarray,
    pos_b: np.ndarray,
    rot_b: np.ndarray,
    *,
    tol: float = 1e-9,
) -> Proximity:
    """α*, contact point and ``∂α/∂p_b`` for ``N`` poses of one shape pair, by the SOCP.

    ``pos_*`` (N, 3) [m], ``rot_*`` (N, 3, 3). Coincident origins give α* = 0, zero gradient.
    """
    pa = np.asarray(pos_a, dtype=float).reshape(-1, 3)
    pb = np.asarray(pos_b, dtype=float).reshape(-1, 3)
    ra = np.asarray(rot_a, dtype=float).reshape(-1, 3, 3)
    rb = np.asarray(rot_b, dtype=float).reshape(-1, 3, 3)
    d = pb - pa
    dn = np.linalg.norm(d, axis=1)
    kappa = shape_a.size + shape_b.size
    coincident = dn <= 1e-14 * kappa
    dhat = np.where(
        coincident[:, None], [kappa, 0.0, 0.0], d * (kappa / np.where(coincident, 1.0, dn))[:, None]
    )
    c, g, h, n_lp, n_soc, (la, sa) = normalised_problem(shape_a, shape_b, ra, rb, dhat)
    sol, _ = newton_refine(c, g, h, n_lp, n_soc, solve_socp(c, g, h, n_lp, n_soc, tol=tol))

    # Shape a owns LP rows [0, la) and SOC rows [n_lp, n_lp + sa); shape b the rest.
    mask_a = np.zeros(g.shape[1], dtype=bool)
    mask_a[:la] = True
    mask_a[n_lp : n_lp + sa] = True
    gx_lam = g[:, :, :3] * sol.lam[:, :, None]
    f_a = -gx_lam[:, mask_a].sum(axis=1)
    f_b = -gx_lam[:, ~mask_a].sum(axis=1)
    scale = np.where(coincident, 0.0, dn / kappa)
    alpha = sol.z[:, 3] * scale
    point = pa + sol.z[:, :3] * scale[:, None]
    force = np.where(coincident[:, None], 0.0, 0.5 * (f_b - f_a))
    return Proximity(alpha, point, force, pa, pb)
