"""The Stage-3 seed's torques and contact forces (paper §IV-D): at each knot, the contact
forces that balance the reference motion inside their friction cones, and the torques
they leave to the joints.

crocoddyl's ``quasiStatic`` takes the minimum-norm torques of ``M a + h = Sᵀτ + Jᵀf`` at
``a = 0``; it knows neither friction cones nor torque limits, so with a foot and a palm
on a wall it hangs ~140 N on the palm, vertically (outside any wall's cone), and asks the
wrists for 2-3.6x their torque limit. Here, per knot, a small QP (proxsuite, dense):

    min_f  w_b ‖Σ J_b,cᵀ f_c − b_b‖² + Σ_j ((b_j − Σ J_j,cᵀ f_c) / τ̄_j)² + ε ‖f‖²
    s.t.   A_c f_c ≤ ub_c (crocoddyl's wrench cones for feet, friction cones for palms),

with ``b = rnea(q, v, a)`` of the reference (``a`` its finite-difference acceleration),
``J`` the contact Jacobians (LOCAL_WORLD_ALIGNED, as the contact models), rows ``b`` of
the floating base and ``j`` of the joints, ``τ̄`` the torque limits. The base equation is
a heavy penalty rather than an equality so postures that no cone-respecting forces can
hold still get the closest balance. The torques are ``τ = b_j − Σ J_j,cᵀ f_c``.
"""

from __future__ import annotations

from collections.abc import Sequence

import crocoddyl
import numpy as np
import pinocchio as pin
import proxsuite

from cwbp_gym.robot import g1
from cwbp_planner.stage3.problem import FOOT_HALF_SIZE, RobotContext, Stage3Problem

_BIG = 1e20  # proxsuite's stand-in for an infinite bound


def _cone(contact, facets: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rot = np.asarray(contact.rotation)
    if contact.frame in g1.FOOT_FRAMES:
        cone = crocoddyl.WrenchCone(rot, contact.mu, np.asarray(FOOT_HALF_SIZE))
    else:
        cone = crocoddyl.FrictionCone(rot, contact.mu, facets, True)
    return np.asarray(cone.A), np.clip(cone.lb, -_BIG, _BIG), np.clip(cone.ub, -_BIG, _BIG)


def balanced_controls(
    ctx: RobotContext,
    problem: Stage3Problem,
    ts: np.ndarray,
    xs: Sequence[np.ndarray],
    dt: float,
    *,
    base_weight: float = 1e4,
    force_weight: float = 1e-4,
    friction_facets: int = 4,
) -> tuple[list[np.ndarray], list[dict[str, np.ndarray]]]:
    """Seed torques and contact forces of the knots ``xs`` (N + 1 states) at times ``ts``.

    Returns ``(us, forces)``: N torque vectors (nu,) [N m] and, per knot, {frame: force}
    (6,) for feet / (3,) for palms and knees [N, N m], world-aligned at the frame."""
    model = ctx.model
    data = model.createData()
    nq = model.nq
    effort = ctx.effort
    us, forces = [], []
    for k in range(len(xs) - 1):
        q, v = xs[k][:nq], xs[k][nq:]
        a = (xs[k + 1][nq:] - v) / dt
        b = pin.rnea(model, data, q, v, a) + model.armature * a  # rnea omits rotor inertia
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        contacts = problem.phases[problem.phase_at(float(ts[k]))].contacts
        cols, cones, sizes = [], [], []
        for c in contacts:
            dim = 6 if c.frame in g1.FOOT_FRAMES else 3
            jac = pin.getFrameJacobian(
                model, data, model.getFrameId(c.frame), pin.LOCAL_WORLD_ALIGNED
            )[:dim]
            cols.append(jac.T)
            cones.append(_cone(c, friction_facets))
            sizes.append(dim)
        if not cols:  # flight: nothing to distribute
            us.append(b[6:].copy())
            forces.append({})
            continue
        jt = np.hstack(cols)  # (nv, nf)
        jb, jj = jt[:6], jt[6:]
        w2 = 1.0 / effort**2
        hess = 2.0 * (
            base_weight * jb.T @ jb + jj.T @ (w2[:, None] * jj) + force_weight * np.eye(jt.shape[1])
        )
        grad = -2.0 * (base_weight * jb.T @ b[:6] + jj.T @ (w2 * b[6:]))
        nf = jt.shape[1]
        rows = sum(cn[0].shape[0] for cn in cones)
        cmat, lo, hi = np.zeros((rows + len(effort), nf)), np.empty(rows), np.empty(rows)
        cmat[rows:] = jj  # torque limits: |b_j - J_jᵀ f| <= τ̄
        lo = np.concatenate([lo, b[6:] - effort])
        hi = np.concatenate([hi, b[6:] + effort])
        r = col = 0
        for (amat, lb, ub), dim in zip(cones, sizes, strict=True):
            cmat[r : r + amat.shape[0], col : col + dim] = amat
            lo[r : r + amat.shape[0]], hi[r : r + amat.shape[0]] = lb, ub
            r, col = r + amat.shape[0], col + dim
        res = proxsuite.proxqp.dense.solve(
            hess,
            grad,
            None,
            None,
            cmat,
            lo,
            hi,
            eps_abs=1e-8,
            max_iter=2000,
            primal_infeasibility_solving=True,
        )
        f = np.asarray(res.x)
        us.append(b[6:] - jj @ f)
        out, col = {}, 0
        for c, dim in zip(contacts, sizes, strict=True):
            out[c.frame] = f[col : col + dim].copy()
            col += dim
        forces.append(out)
    return us, forces
