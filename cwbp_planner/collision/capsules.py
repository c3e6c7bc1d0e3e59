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
their own smallest scaling (five of the nine can be ruled out in advance, see
`_parallelogram_gauge`), each a closed form:

* ball at ``q``: smallest root of ``‖d - α q‖ = α ρ``, ``α = ‖d‖² / (d·q + √Δ)``;
* edge cylinder: the same in the plane normal to the edge, kept if the foot point lies on
  the edge;
* slab: ``α = |d·n| / ρ``, kept if the foot point lies in ``α P`` (only for axes more than
  1e-6 rad from parallel; nearer, the edge cylinders cover the slab to ``O(L² θ² / ρ)``).

When one side of every pair in the batch is a sphere, ``P`` is a segment and ``C`` a capsule
whose gauge has a two-case closed form (`_segment_gauge`: cylinder side or end cap).
Pieces are evaluated on scalars (``d·d, d·b_a, d·b_b, b_a·b_b, det[d, b_a, b_b]``), so the
cost is a few dozen NumPy passes over ``N`` pairs: with gradients, ~0.15 µs (sphere-sphere),
~0.2-0.3 µs (sphere-capsule) and ~0.4 µs (capsule-capsule) per pair at ``N = 1000`` on the
2-core CI machine (``benchmarks/bench_dcol.py``). It is exact up to rounding (no iteration,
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
_UNIT_TOL = 1e-6  # accepted |‖axis‖ - 1| with check_axes


def _ball_alpha(dd: np.ndarray, dq: np.ndarray, qq: np.ndarray, rho2: np.ndarray) -> np.ndarray:
    """Smallest ``α ≥ 0`` with ``‖d - α q‖ ≤ α ρ``, from ``d·d, d·q, q·q, ρ²``; inf if none."""
    den = dq + np.sqrt(dq * dq + (rho2 - qq) * dd)  # nan where the discriminant is < 0
    return np.where(den > 0.0, dd / den, np.inf)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise dot product of (3, N) arrays."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _columns(v: np.ndarray, n: int, check: bool) -> np.ndarray:
    """(N, 3) or (3,) directions as a contiguous, normalised (3, N) array."""
    v = np.broadcast_to(np.asarray(v, dtype=float), (n, 3))
    norm = np.sqrt(np.einsum("ij,ij->i", v, v))
    if check and not np.all(np.abs(norm - 1.0) <= _UNIT_TOL):
        raise CollisionError("capsule_proximity: axes must be unit vectors (R[:, 2])")
    return np.ascontiguousarray(v.T) / norm


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise cross product of (3, N) arrays."""
    return np.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _per_pair(v: np.ndarray | float, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(v, dtype=float), (n,))


def _segment_gauge(dd: np.ndarray, dz: np.ndarray, h: np.ndarray, rho2: np.ndarray) -> np.ndarray:
    """Gauge (N,) of ``{t e : |t| ≤ h} ⊕ B(ρ)`` at ``d``, from ``d·d`` and ``dz = d·e``.

    Cylinder side when the foot lies within the segment (``|dz| ρ ≤ h ‖d_⊥‖``), else the
    end cap: ``α = ‖d‖² / (h |dz| + √(ρ² ‖d‖² - h² ‖d_⊥‖²))``.
    """
    perp2 = np.maximum(dd - dz * dz, 0.0)
    side = dz * dz * rho2 <= h * h * perp2
    cap = dd / (h * np.abs(dz) + np.sqrt(np.maximum(rho2 * dd - h * h * perp2, 0.0)))
    return np.where(side, np.sqrt(perp2 / rho2), cap)


def _sign(x: np.ndarray) -> np.ndarray:
    return np.copysign(1.0, x)


def _parallelogram_gauge(
    d: np.ndarray, ba: np.ndarray, bb: np.ndarray, dd: np.ndarray, ha, hb, rho2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """α* (N,) and the foot ``(u, v)`` on ``P`` at unit scale, from the pieces of ``C``.

    Of the four corner balls, two share each ``|q|`` and the one with the larger ``d·q``
    always scales less, so two remain; an edge cylinder can only be hit from outside its
    edge, which fixes its side (``u = h_a sign(k_a)``, ``v = h_b sign(k_b)``): five pieces.
    """
    da, db, c = _dot(d, ba), _dot(d, bb), _dot(ba, bb)
    s2 = np.maximum(1.0 - c * c, 0.0)
    slack = _CHECK_TOL * np.sqrt(dd)
    ka, kb = da - c * db, c * da - db  # ‖d‖ sinθ × in-plane components normal to b_b, b_a
    ua, vb, hh = ha * da, hb * db, 2.0 * ha * hb * c
    q2 = ha * ha + hb * hb
    sig_m, sig_p, sig_a, sig_b = _sign(ua - vb), _sign(ua + vb), _sign(ka), _sign(kb)
    # Rows: corner (u, v) = σ(h_a, h_b), corner σ'(h_a, -h_b), edge u = σ_a h_a, edge v = σ_b h_b.
    perp_b, perp_a = np.maximum(dd - db * db, 0.0), np.maximum(dd - da * da, 0.0)
    cand = _ball_alpha(
        np.stack([dd, dd, perp_b, perp_a]),
        np.stack([np.abs(ua - vb), np.abs(ua + vb), ha * np.abs(ka), hb * np.abs(kb)]),
        np.stack([q2 - hh, q2 + hh, ha * ha * s2, hb * hb * s2]),
        rho2,
    )
    # An edge counts only if its foot point (the free coordinate w c - x/α) is on the edge.
    wa, wb = sig_a * ha, sig_b * hb
    ok_a = np.abs(cand[2] * wa * c - db) <= cand[2] * hb + slack
    ok_b = np.abs(cand[3] * wb * c + da) <= cand[3] * ha + slack
    cand[2] = np.where(ok_a, cand[2], np.inf)
    cand[3] = np.where(ok_b, cand[3], np.inf)
    # The slab over P's interior (axes not parallel): α = |d · b_a × b_b| / (ρ sin θ).
    usable = (s2 > _PARALLEL_S2) & (ha > 0) & (hb > 0)
    tri = (
        d[0] * (ba[1] * bb[2] - ba[2] * bb[1])
        + d[1] * (ba[2] * bb[0] - ba[0] * bb[2])
        + d[2] * (ba[0] * bb[1] - ba[1] * bb[0])
    )
    slab = np.abs(tri) / np.sqrt(s2 * rho2)
    slab_ok = usable & (np.abs(ka) <= slab * ha * s2 + slack)
    slab_ok &= np.abs(kb) <= slab * hb * s2 + slack
    alpha = np.minimum(cand.min(axis=0), np.where(slab_ok, slab, np.inf))
    inv = np.where(dd > 0.0, 1.0 / alpha, 0.0)
    # Foot (u, v) of the winning piece: the slab's unless a row above attains the minimum.
    s2_safe = np.where(usable, s2, 1.0)
    u, v = ka * inv / s2_safe, kb * inv / s2_safe
    rows_u = (sig_m * ha, sig_p * ha, wa, wb * c + da * inv)
    rows_v = (sig_m * hb, -sig_p * hb, wa * c - db * inv, wb)
    for row in (3, 2, 1, 0):
        won = cand[row] == alpha
        u, v = np.where(won, rows_u[row], u), np.where(won, rows_v[row], v)
    return alpha, np.clip(u, -ha, ha), np.clip(v, -hb, hb)


def _pair_inputs(pos_a, pos_b, radius_a, radius_b, length_a, length_b):
    """Checked per-pair arrays: centres (N, 3), radii (N,), half lengths (N,) [m], and
    whether each side is all spheres."""
    pa = np.asarray(pos_a, dtype=float).reshape(-1, 3)
    pb = np.asarray(pos_b, dtype=float).reshape(-1, 3)
    n = pa.shape[0]
    if pb.shape != (n, 3):
        raise CollisionError(f"capsule_proximity: pos_a {pa.shape} and pos_b {pb.shape} differ")
    r_a, r_b = np.asarray(radius_a, dtype=float), np.asarray(radius_b, dtype=float)
    l_a, l_b = np.asarray(length_a, dtype=float), np.asarray(length_b, dtype=float)
    if not (np.all(r_a > 0) and np.all(r_b > 0) and np.all(l_a >= 0) and np.all(l_b >= 0)):
        raise CollisionError("capsule_proximity: radii must be > 0 and lengths >= 0")
    sphere_a, sphere_b = not np.any(l_a > 0), not np.any(l_b > 0)
    ra, rb = _per_pair(r_a, n), _per_pair(r_b, n)
    ha, hb = _per_pair(0.5 * l_a, n), _per_pair(0.5 * l_b, n)
    return pa, pb, ra, rb, ha, hb, sphere_a, sphere_b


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
    check_axes: bool = False,
) -> Proximity:
    """α* for ``N`` capsule pairs (length 0 = sphere), with gradients unless ``gradient=False``.

    Args:
        pos_a, pos_b: (N, 3) capsule centres [m].
        axis_a, axis_b: (N, 3) or (3,) world axis directions (normalised here; ``R[:, 2]``
            of the pose). Ignored for spheres.
        radius_a, radius_b: (N,) or scalar radii [m], > 0.
        length_a, length_b: (N,) or scalar cylinder lengths ``L`` [m], >= 0.
        gradient: also return the contact point and the gradients.
        check_axes: raise `CollisionError` unless the (non-sphere) axes are unit to 1e-6.

    Returns:
        `Proximity` with ``alpha`` (N,). ``alpha > 1``: separated; ``<= 1``: in contact.
    """
    pa, pb, ra, rb, ha, hb, sphere_a, sphere_b = _pair_inputs(
        pos_a, pos_b, radius_a, radius_b, length_a, length_b
    )
    n = pa.shape[0]

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d = np.ascontiguousarray((pb - pa).T)  # (3, N): every quantity is a row of length N
        dd = _dot(d, d)
        rho2 = (ra + rb) ** 2
        ba = None if sphere_a else _columns(axis_a, n, check_axes)
        bb = None if sphere_b else _columns(axis_b, n, check_axes)
        if sphere_a:  # C = {-v b_b} ⊕ B(ρ) (also sphere-sphere: h_b = 0)
            db = _dot(d, bb) if bb is not None else np.zeros(n)
            alpha = _segment_gauge(dd, db, hb, rho2)
        elif sphere_b:  # C = {u b_a} ⊕ B(ρ)
            da = _dot(d, ba)
            alpha = _segment_gauge(dd, da, ha, rho2)
        else:
            alpha, u, v = _parallelogram_gauge(d, ba, bb, dd, ha, hb, rho2)
        coincident = dd == 0.0
        alpha = np.where(coincident, 0.0, alpha)
        if not np.all(np.isfinite(alpha)):
            bad = np.flatnonzero(~np.isfinite(alpha))[:5]
            raise CollisionError(f"capsule_proximity: no finite α for pairs {bad.tolist()}")
        if not gradient:
            return Proximity(alpha, None, None, pa, pb)

        # Normal ν = (d/α - q)/ρ at the foot q = u b_a - v b_b, contact point and force.
        inv = np.where(coincident, 0.0, 1.0 / alpha)
        foot = d * inv
        if sphere_a:
            if bb is not None:
                foot -= np.clip(db * inv, -hb, hb) * bb  # q = t b_b (v = -t)
        elif sphere_b:
            u = np.clip(da * inv, -ha, ha)
            foot -= u * ba
        else:
            foot += v * bb - u * ba
        # ‖foot‖ = ρ, so ν = foot/ρ and f = ν/(ν·d/α) = foot α/(foot·d).
        nu = foot / np.sqrt(rho2)
        force = foot * (alpha / _dot(foot, d))
        any_coincident = bool(coincident.any())
        if any_coincident:
            force = np.where(coincident, 0.0, force)
        # ∂α/∂ω = ∓(x* - p) × f; only the axis part of the lever arm survives (ν ∥ f).
        rot_a = np.zeros((3, n)) if sphere_a else -alpha * u * _cross(ba, force)
        if not sphere_b:
            v = -np.clip(db * inv, -hb, hb) if sphere_a else v
        rot_b = np.zeros((3, n)) if sphere_b else alpha * v * _cross(bb, force)
        arm = ra * nu if sphere_a else u * ba + ra * nu  # (x* - p_a) / α
        point = pa.T + alpha * arm
        if any_coincident:
            point = np.where(coincident, pa.T, point)
    # (N, 3) views of the (3, N) rows: no copies.
    return Proximity(alpha, point.T, force.T, pa, pb, rot_a.T, rot_b.T)
