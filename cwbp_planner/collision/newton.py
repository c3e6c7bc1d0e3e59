"""Newton refinement of interior-point solutions on their identified active set.

Where a contact is curved, the objective α is flat to second order along the contact's
tangent plane, so an interior-point iterate with duality gap ``ε`` has contact point and
multipliers accurate only to ``O(√ε)`` (seen identically with Clarabel). The exact optimum
solves a smooth square system once the active set is known; a few Newton steps on it,
started from the IPM point, converge quadratically to rounding.

With ``s(z) = h - G z``: an LP row is active if ``λ_j > s_j``; a 4-D cone block is active if
``λ_0 > s_0 - ‖s_1‖`` (its ``s`` then lies on the boundary and ``λ = t J s``, ``J =
diag(1, -1, -1, -1)``, ``t ≥ 0``; the proximity problems never put a block at the apex, as
``α > 0``, and a general problem that does is left unrefined). Unknowns
``(z, t, λ_lp)``; equations

    Σ_k t_k G_kᵀ J s_k + G_lpᵀ λ_lp + c = 0,   ½ s_kᵀ J s_k = 0 (active k),  s_j = 0 (active j)

and ``t_k = 0`` / ``λ_j = 0`` for inactive ones. Where the multipliers are not unique (a
polytope vertex shared by more than three faces, parallel faces) the system is
rank-deficient but consistent: problems that LU-based Newton steps do not refine are
retried with minimum-norm steps (normal equations with a 1e-13 relative
Levenberg-Marquardt term, the pseudo-inverse step to rounding). A refined
solution is kept only if the residual falls below ``1e-12 (1 + max |λ|)`` with
``t, λ ≥ -1e-9`` and the inactive rows feasible to 1e-9; else the IPM solution stands
(e.g. a contact feature about to change).
"""

from __future__ import annotations

import numpy as np

from cwbp_planner.collision.socp import SocpSolution

__all__ = ["newton_refine"]

_JN = np.array([1.0, -1.0, -1.0, -1.0])
_FEAS_TOL = 1e-9  # slack allowed on inactive rows and on the multipliers' signs


def _jacobian(t, g_q, jsg, g_lp, act_q, act_lp) -> np.ndarray:
    """Jacobian (N, n + k + l, n + k + l) of the refinement system in ``(z, t, λ_lp)``."""
    nb, n_soc, _, n = g_q.shape
    n_lp = g_lp.shape[1]
    jac = np.zeros((nb, n + n_soc + n_lp, n + n_soc + n_lp))
    gq = g_q.reshape(nb, 4 * n_soc, n)
    weight = (t[:, :, None] * _JN).reshape(nb, 4 * n_soc, 1)  # t_k J on each block's rows
    jac[:, :n, :n] = -np.swapaxes(gq * weight, 1, 2) @ gq
    jac[:, :n, n : n + n_soc] = np.swapaxes(jsg, 1, 2)
    jac[:, :n, n + n_soc :] = np.swapaxes(g_lp, 1, 2)
    jac[:, n : n + n_soc, :n] = np.where(act_q[..., None], -jsg, 0.0)
    jac[:, n : n + n_soc, n : n + n_soc] = np.where(act_q[:, None, :], 0.0, np.eye(n_soc))
    jac[:, n + n_soc :, :n] = np.where(act_lp[..., None], -g_lp, 0.0)
    jac[:, n + n_soc :, n + n_soc :] = np.where(act_lp[:, None, :], 0.0, np.eye(n_lp))
    return jac


def _solve(jac: np.ndarray, res: np.ndarray, regularised: bool) -> np.ndarray:
    """Newton steps (N, size): LU, or the regularised normal equations ``(JᵀJ + μI) δ = Jᵀr``
    (``μ = 1e-13 tr JᵀJ``), the minimum-norm (pseudo-inverse) step to rounding where the
    multipliers are not unique and the system is rank-deficient but consistent."""
    if not regularised:
        try:
            return np.linalg.solve(jac, res[..., None])[..., 0]
        except np.linalg.LinAlgError:  # exactly singular systems: those take the other step
            det = np.linalg.det(jac)
            ok = np.isfinite(det) & (det != 0.0)
            step = _solve(jac, res, regularised=True)
            step[ok] = np.linalg.solve(jac[ok], res[ok][..., None])[..., 0]
            return step
    jt = np.swapaxes(jac, 1, 2)
    jtj = jt @ jac
    mu = 1e-13 * np.trace(jtj, axis1=1, axis2=2)[:, None, None] * np.eye(jac.shape[1])
    return np.linalg.solve(jtj + mu, jt @ res[..., None])[..., 0]


def _newton(c, G, h, n_lp, n_soc, sol, steps, tol, regularised):
    """Newton iterations from ``sol``; returns ``(z, s, λ, good)``."""
    nb, _, n = G.shape
    g_lp, g_q = G[:, :n_lp], G[:, n_lp:].reshape(nb, n_soc, 4, n)
    h_lp, h_q = h[:, :n_lp], h[:, n_lp:].reshape(nb, n_soc, 4)
    s0 = h - np.einsum("nmi,ni->nm", G, sol.z)
    sq0, lq0 = s0[:, n_lp:].reshape(nb, n_soc, 4), sol.lam[:, n_lp:].reshape(nb, n_soc, 4)
    act_lp = sol.lam[:, :n_lp] > s0[:, :n_lp]
    act_q = lq0[..., 0] > sq0[..., 0] - np.linalg.norm(sq0[..., 1:], axis=-1)
    z = sol.z.copy()
    t = np.where(act_q, lq0[..., 0] / sq0[..., 0], 0.0)
    lam_lp = np.where(act_lp, sol.lam[:, :n_lp], 0.0)
    for it in range(steps + 1):
        s_lp = h_lp - np.einsum("nmi,ni->nm", g_lp, z)
        s_q = h_q - np.einsum("nkji,ni->nkj", g_q, z)
        js = s_q * _JN  # (N, k, 4)
        jsg = np.einsum("nkj,nkji->nki", js, g_q)  # (Js_k)ᵀ G_k  (N, k, n)
        f1 = np.einsum("nk,nki->ni", t, jsg) + np.einsum("nj,nji->ni", lam_lp, g_lp) + c
        f2 = np.where(act_q, 0.5 * np.einsum("nkj,nkj->nk", s_q, js), t)
        f3 = np.where(act_lp, s_lp, lam_lp)
        res = np.concatenate([f1, f2, f3], axis=1)
        rnorm = np.linalg.norm(res, axis=1)
        todo = np.flatnonzero(rnorm > 1e-2 * tol)  # the converged ones are left alone
        if it == steps or todo.size == 0:
            break
        jac = _jacobian(t[todo], g_q[todo], jsg[todo], g_lp[todo], act_q[todo], act_lp[todo])
        step = _solve(jac, res[todo], regularised)
        z[todo] -= step[:, :n]
        t[todo] -= step[:, n : n + n_soc]
        lam_lp[todo] -= step[:, n + n_soc :]
    feas_lp = np.all(act_lp | (s_lp >= -_FEAS_TOL), axis=1)
    gap_q = s_q[..., 0] - np.linalg.norm(s_q[..., 1:], axis=-1)
    feas_q = np.all(act_q | (gap_q >= -_FEAS_TOL), axis=1)
    lam = np.concatenate([lam_lp, (t[..., None] * js).reshape(nb, -1)], axis=1)
    s = np.concatenate([s_lp, s_q.reshape(nb, -1)], axis=1)
    apex = np.any(act_q & (s_q[..., 0] <= 1e-8), axis=1)  # λ = t J s does not hold there
    good = (rnorm <= tol * (1.0 + np.abs(lam).max(axis=1))) & feas_lp & feas_q & ~apex
    good &= np.all(t >= -_FEAS_TOL, axis=1) & np.all(lam_lp >= -_FEAS_TOL, axis=1)
    return z, s, lam, good


def newton_refine(
    c: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    n_lp: int,
    n_soc: int,
    sol: SocpSolution,
    *,
    steps: int = 4,
    tol: float = 1e-12,
) -> tuple[SocpSolution, np.ndarray]:
    """Refine ``sol`` of `cwbp_planner.collision.socp.solve_socp`; returns it and a mask (N,)
    of the refined problems (the others keep the IPM solution)."""
    z, s, lam = sol.z.copy(), sol.s.copy(), sol.lam.copy()
    good = np.zeros(G.shape[0], dtype=bool)
    todo = np.arange(G.shape[0])
    with np.errstate(all="ignore"):
        for regularised in (False, True):  # LU for all, then the minimum-norm steps
            if todo.size == 0:
                break
            part = SocpSolution(sol.z[todo], sol.s[todo], sol.lam[todo], sol.iterations[todo])
            zp, sp, lp, ok = _newton(
                c, G[todo], h[todo], n_lp, n_soc, part, steps, tol, regularised
            )
            idx = todo[ok]
            z[idx], s[idx], lam[idx], good[idx] = zp[ok], sp[ok], lp[ok], True
            todo = todo[~ok]
    return SocpSolution(z, s, lam, sol.iterations), good
