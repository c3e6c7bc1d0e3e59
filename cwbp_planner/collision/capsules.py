"""Closed-form α* and gradients for sphere/capsule pairs, vectorised over many pairs.

A sphere is a capsule of length 0, so one kernel serves sphere-sphere, sphere-capsule and
capsule-capsule (the Stage-2 pairs: torso capsule against palm/knee/ankle spheres).

**Formulation.** With ``d = p_b - p_a``, ``x ∈ S_a(α) ∩ S_b(α)`` iff ``d ∈ α C`` for the
Minkowski difference ``C = S_a ⊕ (-S_b) = P ⊕ B(ρ)``: the parallelogram
``P = {u b_a - v b_b : |u| ≤ L_a/2, |v| ≤ L_b/2}`` swept by a ball of radius
``ρ = R_a + R_b``. So ``α* = min{α ≥ 0 : dist(d, α P) ≤ α ρ}``, the gauge of ``C`` at ``d``.
``C`` is the union of nine convex pieces (balls at the four corners of ``P``, cylinders
along its four edges, and the slab ``P × [-ρ, ρ]`` along ``n = b_a × b_b``); since
``d ∈ αC`` iff ``d ∈ α·piece`` for some piece, ``α*`` is the minimum over the pieces of
their own smallest scaling, each a closed form:

* ball at ``q``: smallest root of ``‖d - α q‖ = α ρ``, ``α = ‖d‖² / (d·q + √Δ)``;
* edge cylinder: the same in the plane normal to the edge, kept if the foot point lies on
  the edge;
* slab: ``α = |d·n| / ρ``, kept if the foot point lies in ``α P`` (only for axes more than
  1e-6 rad from parallel; nearer, the edge cylinders cover the slab to ``O(L² θ² / ρ)``).

Pieces are evaluated on scalars (``d·d, d·b_a, d·b_b, b_a·b_b, det[d, b_a, b_b]``), so the
cost is a few dozen NumPy passes over ``N`` pairs: ~0.1-0.2 µs per pair with gradients for
``N ≥ 1000`` (see ``benchmarks/bench_dcol.py``). It is exact up to rounding (no iteration,
no tolerance). The winning piece gives the foot point ``q ∈ P``, the normal
``ν = (d/α - q)/ρ``, the contact point ``x* = p_a + α (u b_a + R_a ν)`` and
``f = ∂α/∂p_b = ν / (ν · d/α)`` (see `cwbp_planner.collision.gradients`). ``d = 0``
gives ``α* = 0`` and a zero gradient.
"""

from __future__ import annotations

import numpy as np

from cwbp_planner.collision.errors import CollisionError
from cwbp_planner.collision.gradients import Proximity

__all__ = ["capsule_proximity"]

_PARALLEL_S2 = 1e-12  # sin² of the angle below which the axes count as parallel
_CHECK_TOL = 1e-12  # relative slack of the foot-point checks (a miss falls to a corner)


def _ball_alpha(dd: np.ndarray, dq: np.ndarray, qq: np.ndarray, rho2: np.ndarray) -> np.ndarray:
    """Smallest ``α ≥ 0`` with ``‖d - α q‖ ≤ α ρ``, from ``d·d, d·q, q·q, ρ²``; inf if none."""
    disc = dq * dq + (rho2 - qq) * dd
    den = dq + np.sqrt(np.maximum(disc, 0.0))
    ok = (disc >= 0.0) & (den > 0.0)
    return np.where(ok, dd / np.where(ok, den, 1.0), np.inf)


def capsule_proximity(
    pos_a: np.ndarray,
    axis_a: np.ndarray,
    radius_a: np.ndarray | float,
    length_a: np.ndarray | float,
    pos_b: np.ndarray,
    axis_b: np.ndarray,
    radius_b: np.ndarray | float,
    length_b: np.ndarray | float,
    *,
    gradient: bool = True,
) -> Proximity:
    """α* for ``N`` capsule pairs (length 0 = sphere), with gradients unless ``gradient=False``.

    Args:
        pos_a, pos_b: (N, 3) capsule centres [m].
        axis_a, axis_b: (N, 3) world axis directions (normalised here; ``R[:, 2]`` of the
            pose). Ignored for spheres.
        radius_a, radius_b: (N,) or scalar radii [m], > 0.
        length_a, length_b: (N,) or scalar cylinder lengths ``L`` [m], >= 0.
        gradient: also return the contact point and ``∂α/∂p_b``.

    Returns:
        `Proximity` with ``alpha`` (N,). ``alpha > 1``: separated; ``<= 1``: in contact.
    """
    pa = np.asarray(pos_a, dtype=float).reshape(-1, 3)
    pb = np.asarray(pos_b, dtype=float).reshape(-1, 3)
    n = pa.shape[0]
    ba = np.broadcast_to(np.asarray(axis_a, dtype=float), (n, 3))
    bb = np.broadcast_to(np.asarray(axis_b, dtype=float), (n, 3))
    ba = ba / np.sqrt(np.einsum("ij,ij->i", ba, ba))[:, None]
    bb = bb / np.sqrt(np.einsum("ij,ij->i", bb, bb))[:, None]
    ra = np.broadcast_to(np.asarray(radius_a, dtype=float), (n,))
    rb = np.broadcast_to(np.asarray(radius_b, dtype=float), (n,))
    ha = 0.5 * np.broadcast_to(np.asarray(length_a, dtype=float), (n,))
    hb = 0.5 * np.broadcast_to(np.asarray(length_b, dtype=float), (n,))
    if pb.shape != (n, 3) or not (np.all(ra > 0) and np.all(rb > 0)):
        raise CollisionError("capsule_proximity: need pos (N, 3) pairs and radii > 0")
    if not (np.all(ha >= 0) and np.all(hb >= 0)):
        raise CollisionError("capsule_proximity: lengths must be >= 0")

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d = pb - pa
        dd = np.einsum("ij,ij->i", d, d)
        da = np.einsum("ij,ij->i", d, ba)
        db = np.einsum("ij,ij->i", d, bb)
        c = np.einsum("ij,ij->i", ba, bb)
        s2 = np.maximum(1.0 - c * c, 0.0)
        rho = ra + rb
        rho2 = rho * rho
        slack = _CHECK_TOL * np.sqrt(dd)

        # Corners q = u b_a - v b_b with (u, v) in {±h_a} x {±h_b}.
        us = np.stack([ha, ha, -ha, -ha], axis=1)
        vs = np.stack([hb, -hb, hb, -hb], axis=1)
        dq = us * da[:, None] - vs * db[:, None]
        qq = us * us + vs * vs - 2.0 * us * vs * c[:, None]
        cand = [_ball_alpha(dd[:, None], dq, qq, rho2[:, None])]

        # Edges u = ±h_a (direction b_b), then v = ±h_b (direction b_a).
        dd_perp_b = np.maximum(dd - db * db, 0.0)
        dd_perp_a = np.maximum(dd - da * da, 0.0)
        for sign in (1.0, -1.0):
            u = sign * ha
            al = _ball_alpha(dd_perp_b, u * (da - c * db), u * u * s2, rho2)
            ok = np.abs(al * u * c - db) <= al * hb + slack
            cand.append(np.where(ok, al, np.inf)[:, None])
        for sign in (1.0, -1.0):
            v = sign * hb
            al = _ball_alpha(dd_perp_a, -v * (db - c * da), v * v * s2, rho2)
            ok = np.abs(da + al * v * c) <= al * ha + slack
            cand.append(np.where(ok, al, np.inf)[:, None])

        # Slab over the parallelogram's interior.
        tri = np.einsum("ij,ij->i", d, np.cross(ba, bb))
        usable = (s2 > _PARALLEL_S2) & (ha > 0) & (hb > 0)
        al = np.abs(tri) / (np.sqrt(s2) * rho)
        ok = usable & (np.abs(da - c * db) <= al * ha * s2 + slack)
        ok &= np.abs(c * da - db) <= al * hb * s2 + slack
        cand.append(np.where(ok, al, np.inf)[:, None])

        cand_all = np.concatenate(cand, axis=1)  # (N, 9)
        k = np.argmin(cand_all, axis=1)
        alpha = cand_all[np.arange(n), k]
        coincident = dd == 0.0
        alpha = np.where(coincident, 0.0, alpha)
        if not np.all(np.isfinite(alpha)):
            bad = np.flatnonzero(~np.isfinite(alpha))[:5]
            raise CollisionError(f"capsule_proximity: no finite α for pairs {bad.tolist()}")
        if not gradient:
            return Proximity(alpha, None, None, pa, pb)

        # Foot point (u, v) on P of the winning piece, then normal, contact point, force.
        inv_a = np.where(coincident, 0.0, 1.0 / alpha)
        corner = np.minimum(k, 3)
        u_c = us[np.arange(n), corner]
        v_c = vs[np.arange(n), corner]
        u_a = np.where(k == 4, ha, -ha)
        v_b = np.where(k == 6, hb, -hb)
        u = np.select(
            [k < 4, k < 6, k < 8],
            [u_c, u_a, da * inv_a + v_b * c],
            (da - c * db) * inv_a / np.where(usable, s2, 1.0),
        )
        v = np.select(
            [k < 4, k < 6, k < 8],
            [v_c, u_a * c - db * inv_a, v_b],
            (c * da - db) * inv_a / np.where(usable, s2, 1.0),
        )
        u = np.clip(u, -ha, ha)
        v = np.clip(v, -hb, hb)
        w = d * inv_a[:, None] - u[:, None] * ba + v[:, None] * bb
        nu = w / np.sqrt(np.einsum("ij,ij->i", w, w))[:, None]
        depth = np.einsum("ij,ij->i", nu, d) * inv_a  # σ_a(ν) + σ_b(-ν) [m]
        force = np.where(coincident[:, None], 0.0, nu / depth[:, None])
        point = pa + alpha[:, None] * (u[:, None] * ba + ra[:, None] * nu)
        point = np.where(coincident[:, None], pa, point)
    return Proximity(alpha, point, force, pa, pb)
