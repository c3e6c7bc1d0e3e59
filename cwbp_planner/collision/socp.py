"""Batched primal-dual interior-point method for small second-order cone programs (NumPy).

Solves, for ``N`` problems of one cone structure at once,

    minimise  cᵀz   s.t.  G z + s = h,  s ∈ K        (dual: max -hᵀλ s.t. Gᵀλ + c = 0, λ ∈ K)

with ``K = R₊^{n_lp} × (Q⁴)^{n_soc}`` (``Q⁴ = {(t, u) : ‖u‖ ≤ t}``), ``z`` (n,), ``n ≤ ~6``.
It is the Mehrotra predictor-corrector method with Nesterov-Todd scaling of CVXOPT's
``conelp`` (Vandenberghe, "The CVXOPT linear and quadratic cone program solvers", 2010):
infeasible start from the least-squares points, the normal equations
``(W⁻¹G)ᵀ(W⁻¹G) Δz = r`` (``n × n``) by batched Cholesky with one step of iterative
refinement (QR of ``W⁻¹G`` where Cholesky fails), step lengths in the scaled space and
0.99 of the step to the boundary. Converged problems leave the batch.

**Tolerance.** A problem stops when the duality gap ``sᵀλ ≤ tol``, the primal residual
``‖Gz + s - h‖ ≤ tol max(1, ‖h‖)`` and the dual residual ``‖Gᵀλ + c‖ ≤ 100 tol`` (default
``tol = 1e-10``; the proximity problems are scaled so that ``α = O(1)``). Where rounding
stalls a problem first (W⁻¹ grows like ``μ^-1/2``), its best iterate is returned if it is
within 100x of these, else `CollisionError`. **Cost.** 8-25 iterations, each ``O(N m n²)``.

**Against Clarabel** (`benchmarks/bench_socp.py`: the normalised proximity SOCPs of
`cwbp_planner.collision.conic`, one CPU core). µs per problem, this method vs Clarabel solving
one problem per call through one reused solver (``update(A, b)``), both followed by the
Newton refinement of `cwbp_planner.collision.newton`, which brings both to the same α̂:
within 1e-11 of a tight (1e-12) Clarabel reference, 1e-9 at worst (Clarabel alone, at its
default tolerances: 1e-8 to 1e-7)::

    N (this / Clarabel)        1            10           100         1000
    capsule-box             9070 / 724   1162 / 150   244 / 92     80 / 89
    ellipsoid-ellipsoid     7376 / 687    799 / 130   138 / 67     55 / 63
    box-polytope            7728 / 576   1026 / 264   184 / 139   105 / 146

It is kept for the large batches a `PairSet` makes (one group per shape pair over every knot:
N in the hundreds to thousands), where it is level with or faster than Clarabel without a
per-problem Python loop; Clarabel is 1.3-13x faster below N ~ 300. Stage 2 runs no SOCP today
(its proxies are spheres and capsules, the closed form of `cwbp_planner.collision.capsules`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cwbp_planner.collision.errors import CollisionError

__all__ = ["SocpSolution", "solve_socp"]


def _mv(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product ``a @ x``: (N, p, q) x (N, q) -> (N, p)."""
    return (a @ x[..., None])[..., 0]


def _mtv(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched ``aᵀ @ x``: (N, p, q) x (N, p) -> (N, q)."""
    return (x[:, None, :] @ a)[:, 0]


_DUAL_SLACK = 100.0  # the dual residual is held to 100 tol: W⁻¹ rounding limits it
_ACCEPT = 100.0  # a stalled problem's best iterate is accepted within 100x the tolerances


@dataclass(frozen=True)
class SocpSolution:
    """Primal ``z`` (N, n), slack ``s`` and dual ``lam`` (N, m); ``iterations`` (N,) used."""

    z: np.ndarray
    s: np.ndarray
    lam: np.ndarray
    iterations: np.ndarray


class _Cone:
    """``R₊^{n_lp} × (Q⁴)^{n_soc}`` operations on stacked vectors (N, m)."""

    def __init__(self, n_lp: int, n_soc: int) -> None:
        self.n_lp, self.n_soc = n_lp, n_soc
        self.degree = n_lp + n_soc
        self.e = np.concatenate([np.ones(n_lp), np.tile([1.0, 0.0, 0.0, 0.0], n_soc)])

    def split(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return v[:, : self.n_lp], v[:, self.n_lp :].reshape(v.shape[0], self.n_soc, 4)

    def join(self, lp: np.ndarray, soc: np.ndarray) -> np.ndarray:
        return np.concatenate([lp, soc.reshape(lp.shape[0], -1)], axis=1)

    def prod(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Jordan product ``x ∘ y``."""
        (xl, xq), (yl, yq) = self.split(x), self.split(y)
        q0 = np.einsum("nki,nki->nk", xq, yq)[..., None]
        q1 = xq[..., :1] * yq[..., 1:] + yq[..., :1] * xq[..., 1:]
        return self.join(xl * yl, np.concatenate([q0, q1], axis=-1))

    def div(self, w: np.ndarray, r: np.ndarray) -> np.ndarray:
        """``u`` with ``w ∘ u = r`` for ``w`` in the interior."""
        (wl, wq), (rl, rq) = self.split(w), self.split(r)
        w0, w1, r0, r1 = wq[..., :1], wq[..., 1:], rq[..., :1], rq[..., 1:]
        det = w0 * w0 - np.sum(w1 * w1, axis=-1, keepdims=True)
        u0 = (w0 * r0 - np.sum(w1 * r1, axis=-1, keepdims=True)) / det
        return self.join(rl / wl, np.concatenate([u0, (r1 - u0 * w1) / w0], axis=-1))

    def outside(self, x: np.ndarray) -> np.ndarray:
        """``min t`` with ``x + t e ∈ K`` (N,): negative iff ``x`` is in the interior."""
        xl, xq = self.split(x)
        t = np.full(x.shape[0], -np.inf)
        if self.n_lp:
            t = np.maximum(t, -xl.min(axis=1))
        if self.n_soc:
            t = np.maximum(t, (np.linalg.norm(xq[..., 1:], axis=-1) - xq[..., 0]).max(axis=1))
        return t

    def max_step(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """Largest ``a`` (N,) with ``x + a dx ∈ K`` for ``x`` interior (inf if unbounded)."""
        (xl, xq), (dl, dq) = self.split(x), self.split(dx)
        with np.errstate(divide="ignore", invalid="ignore"):
            a_lp = np.where(dl < 0.0, -xl / dl, np.inf).min(axis=1, initial=np.inf)
            x0, x1, d0, d1 = xq[..., 0], xq[..., 1:], dq[..., 0], dq[..., 1:]
            nx1 = np.linalg.norm(x1, axis=-1)
            qa = d0 * d0 - np.sum(d1 * d1, axis=-1)
            qb = x0 * d0 - np.sum(x1 * d1, axis=-1)
            qc = (x0 - nx1) * (x0 + nx1)
            disc = qb * qb - qa * qc
            den = np.sqrt(np.maximum(disc, 0.0)) - qb
            ok = (disc >= 0.0) & (den > 0.0)
            a_q = np.where(ok, qc / np.where(ok, den, 1.0), np.inf).min(axis=1, initial=np.inf)
        return np.minimum(a_lp, a_q)

    def scaling(self, s: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, ...]:
        """NT scaling: LP ``d`` (N, n_lp) and SOC ``W``, ``W⁻¹`` (N, n_soc, 4, 4); ``W⁻¹s = Wλ``."""
        (sl, sq), (ll, lq) = self.split(s), self.split(lam)
        d = np.sqrt(sl / ll)
        jn = np.array([1.0, -1.0, -1.0, -1.0])

        def jnorm(x: np.ndarray) -> np.ndarray:
            n1 = np.linalg.norm(x[..., 1:], axis=-1)
            return np.sqrt((x[..., 0] - n1) * (x[..., 0] + n1))[..., None]

        aa, bb = jnorm(sq), jnorm(lq)
        sb, lb = sq / aa, lq / bb
        gamma = np.sqrt(0.5 * (1.0 + np.sum(sb * lb, axis=-1, keepdims=True)))
        wb = (sb + jn * lb) / (2.0 * gamma)
        v = wb.copy()
        v[..., 0] += 1.0
        v /= np.sqrt(2.0 * v[..., :1])
        beta = np.sqrt(aa / bb)[..., None]
        vv = v[..., :, None] * v[..., None, :]
        jmat = np.diag(jn)
        w = beta * (2.0 * vv - jmat)
        jv = jn * v
        winv = (2.0 * jv[..., :, None] * jv[..., None, :] - jmat) / beta
        return d, w, winv

    def apply(self, d: np.ndarray, w: np.ndarray, x: np.ndarray, inverse: bool) -> np.ndarray:
        """``W x`` (``w = W``) or ``W⁻¹ x`` (``w = W⁻¹``, ``inverse``) for x (N, m[, k])."""
        lp, soc = x[:, : self.n_lp], x[:, self.n_lp :]
        scale = 1.0 / d if inverse else d
        lp = lp * (scale if x.ndim == 2 else scale[..., None])
        soc = soc.reshape(x.shape[0], self.n_soc, 4, *x.shape[2:])
        soc = w @ soc if x.ndim == 3 else (w @ soc[..., None])[..., 0]
        return np.concatenate([lp, soc.reshape(x.shape[0], -1, *x.shape[2:])], axis=1)


def _cho_solve(low: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``L Lᵀ x = b`` for lower-triangular ``L`` (N, n, n), b (N, n), by substitution
    vectorised over N (n <= 6: a few dozen NumPy calls, no per-matrix LAPACK overhead)."""
    n = b.shape[1]
    y = np.empty_like(b)
    for i in range(n):
        y[:, i] = (b[:, i] - np.einsum("ni,ni->n", low[:, i, :i], y[:, :i])) / low[:, i, i]
    x = np.empty_like(b)
    for i in range(n - 1, -1, -1):
        x[:, i] = (y[:, i] - np.einsum("ni,ni->n", low[:, i + 1 :, i], x[:, i + 1 :])) / low[
            :, i, i
        ]
    return x


def _newton_solver(cone: _Cone, gk, sk, lk, rp, rd):
    """Factor one iteration's Newton system; returns ``λ̃``, scalings and a solve function."""
    d, w, winv = cone.scaling(sk, lk)
    lt = cone.apply(d, w, lk, inverse=False)  # scaled point λ̃ = Wλ = W⁻¹s
    gs = cone.apply(d, winv, gk, inverse=True)  # W⁻¹G (N, m, n)
    # Normal equations (W⁻¹G)ᵀ(W⁻¹G) by Cholesky (QR of W⁻¹G where that fails).
    hess = np.swapaxes(gs, 1, 2) @ gs
    try:
        low = np.linalg.cholesky(hess)
    except np.linalg.LinAlgError:
        low = np.swapaxes(np.linalg.qr(gs, mode="r"), 1, 2)  # Rᵀ R = H as well
    wrp = cone.apply(d, winv, rp, inverse=True)

    def hsolve(b: np.ndarray) -> np.ndarray:
        return _cho_solve(low, b)

    def solve(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Δz, W⁻¹Δs, WΔλ)`` for the scaled complementarity right-hand side ``t``."""
        dz = hsolve(-rd - _mtv(gs, wrp + t))
        vs = _mv(gs, dz) + wrp + t  # W Δλ
        # One step of iterative refinement on the dual equation Gᵀ Δλ = -r_d, which
        # rounding in the ill-conditioned W⁻¹ otherwise leaves at ~eps κ(W)².
        ddz = -hsolve(_mtv(gk, cone.apply(d, winv, vs, inverse=True)) + rd)
        vs = vs + _mv(gs, ddz)
        return dz + ddz, t - vs, vs

    return lt, d, winv, solve


def solve_socp(
    c: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    n_lp: int,
    n_soc: int,
    *,
    tol: float = 1e-10,
    max_iter: int = 60,
) -> SocpSolution:
    """Solve ``N`` cone programs; see the module docstring. Raises `CollisionError` on failure.

    Args:
        c: (n,) cost, shared. G: (N, m, n). h: (N, m), ``m = n_lp + 4 n_soc``.
    """
    cone = _Cone(n_lp, n_soc)
    nb, m, n = G.shape
    if m != n_lp + 4 * n_soc or h.shape != (nb, m) or c.shape != (n,):
        raise CollisionError(f"solve_socp: inconsistent shapes G {G.shape}, h {h.shape}")
    # Least-squares starting points, shifted into the cone interior.
    h0inv = np.linalg.inv(np.einsum("nmi,nmj->nij", G, G))
    z = np.einsum("nij,nmj,nm->ni", h0inv, G, h)
    s = h - np.einsum("nmi,ni->nm", G, z)
    lam = -np.einsum("nmi,nij,j->nm", G, h0inv, c)
    for v in (s, lam):
        t = cone.outside(v)
        shift = t >= -1e-8 * np.maximum(np.linalg.norm(v, axis=1), 1.0)
        v += np.where(shift, 1.0 + t, 0.0)[:, None] * cone.e
    iters = np.zeros(nb, dtype=int)
    hnorm = np.maximum(np.linalg.norm(h, axis=1), 1.0)
    best = np.full(nb, np.inf)  # merit of the best iterate; <= 1 is converged
    z_best, s_best, lam_best = z.copy(), s.copy(), lam.copy()
    act = np.arange(nb)
    for it in range(max_iter + 1):
        zk, sk, lk, gk = z[act], s[act], lam[act], G[act]
        rd = _mtv(gk, lk) + c
        rp = _mv(gk, zk) + sk - h[act]
        gap = np.sum(sk * lk, axis=1)
        with np.errstate(all="ignore"):  # non-finite iterates get an infinite merit
            merit = np.maximum.reduce(
                [
                    gap / tol,
                    np.linalg.norm(rp, axis=1) / (hnorm[act] * tol),
                    np.linalg.norm(rd, axis=1) / (_DUAL_SLACK * tol),
                ]
            )
        merit = np.where(np.isfinite(merit), merit, np.inf)
        better = merit < best[act]
        idx = act[better]
        best[idx] = merit[better]
        z_best[idx], s_best[idx], lam_best[idx] = zk[better], sk[better], lk[better]
        # Stop on convergence, and where rounding makes the iterates diverge (keep the best).
        keep = (merit > 1.0) & (merit <= 1e4 * best[act])
        act, zk, sk, lk, gk = act[keep], zk[keep], sk[keep], lk[keep], gk[keep]
        rd, rp, gap = rd[keep], rp[keep], gap[keep]
        if act.size == 0 or it == max_iter:
            break
        iters[act] += 1
        with np.errstate(all="ignore"):
            lt, d, winv, newton = _newton_solver(cone, gk, sk, lk, rp, rd)
            _, ua, va = newton(-lt)  # affine (predictor) direction
            a_aff = np.minimum(1.0, np.minimum(cone.max_step(lt, ua), cone.max_step(lt, va)))
            mu = gap / cone.degree
            pred = 1.0 - a_aff + np.sum(ua * va, axis=1) / gap * a_aff**2
            sigma = np.clip(pred, 0.0, 1.0) ** 3
            rc = (sigma * mu)[:, None] * cone.e - cone.prod(ua, va)
            dz, us, vs = newton(-lt + cone.div(lt, rc))  # combined direction
            step = np.minimum(cone.max_step(lt, us), cone.max_step(lt, vs))
            step = np.minimum(1.0, 0.99 * step)[:, None]
            z[act] = zk + step * dz
            # Δs from the primal equation itself keeps G z + s - h exact to rounding.
            s[act] = sk - step * (rp + _mv(gk, dz))
            lam[act] = lk + step * cone.apply(d, winv, vs, inverse=True)
    failed = np.flatnonzero(best > _ACCEPT)
    if failed.size:
        raise CollisionError(
            f"solve_socp: {failed.size} of {nb} problems not converged to tol {tol:g} "
            f"in {max_iter} iterations (first: {failed[:5].tolist()})"
        )
    return SocpSolution(z_best, s_best, lam_best, iters)
