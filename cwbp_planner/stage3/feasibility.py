"""The independent feasibility check of a whole-body plan (issue: Stage 3, item 4).

Recomputed from the plan's arrays with Pinocchio and coal only — never from the solver's
report:

* dynamics defect ``max_k ‖x_{k+1} ⊖ f(x_k, u_k)‖∞`` with ``f`` the contact-constrained
  forward dynamics (rigid contacts with Stage 3's Baumgarte velocity gain; feet constrain
  the sole frame's spatial acceleration, palms/knees the point's classical acceleration),
  Euler-integrated — solved here from the KKT system
  ``[M Jᵀ; J 0] [a; −λ] = [S τ − b; −J̇v − k_d J v]``;
* joint position, velocity and torque limits (violation ≤ ``LIMIT_TOL``);
* contact forces inside their cones: true Coulomb cones ``‖f_t‖ ≤ μ f_n``, unilateral
  ``f_n ≥ 0`` and, for feet, the centre of pressure inside the sole rectangle (violation
  ≤ ``CONE_TOL``);
* the largest penetration over every refined self-collision pair and every robot–obstacle
  pair ≤ 2.5 cm. A contact frame's primitives are exempt against the obstacle they touch
  while touching it, and within `CONTACT_TRANSITION` of that contact may overlap it by
  their `contact_depth` (the palm sphere is centred on the palm frame, so touching needs
  that overlap); penetration is then measured for the contact point, not the sphere.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from cwbp_gym.robot import g1
from cwbp_planner.stage3.collision_residual import pair_distances
from cwbp_planner.stage3.problem import FOOT_HALF_SIZE, RobotContext, Stage3Problem, pair_allowances
from cwbp_planner.stage3.tolerances import CONE_TOL, DEFECT_TOL, LIMIT_TOL, PENETRATION_TOL

__all__ = ["CONE_TOL", "DEFECT_TOL", "LIMIT_TOL", "PENETRATION_TOL", "check_plan"]


@dataclass
class FeasibilityReport:
    feasible: bool
    reason: str
    dynamics_defect: float
    max_penetration: float  # [m], >= 0
    joint_position_violation: float
    joint_velocity_violation: float
    torque_violation: float
    cone_violation: float
    #: Per knot (N + 1,): smallest signed distance [m] and smallest joint-limit margin [rad].
    min_distance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_margin: np.ndarray = field(default_factory=lambda: np.zeros(0))
    forces: dict[str, np.ndarray] = field(default_factory=dict)


def contact_dynamics(model, data, q, v, tau, frames, kd: float):
    """Constrained forward dynamics. Returns ``(a (nv,), {frame: world wrench (6,)})``."""
    pin.computeAllTerms(model, data, q, v)
    pin.updateFramePlacements(model, data)
    rows, drift, dims = [], [], []
    rotations = []
    for f in frames:
        fid = model.getFrameId(f)
        if f in g1.FOOT_FRAMES:  # 6D: spatial acceleration and twist in the sole frame
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            acc = pin.getFrameAcceleration(model, data, fid, pin.LOCAL).vector
            vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL).vector
            n = 6
        else:  # 3D: classical acceleration of the point, world-aligned
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            a3 = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            acc, vel = (
                a3.linear,
                pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear,
            )
            n = 3
        rows.append(jac)
        drift.append(acc + kd * vel)
        dims.append(n)
        rotations.append(data.oMf[fid].rotation if n == 6 else np.eye(3))
    tau_full = np.concatenate([np.zeros(6), tau])
    if not rows:
        return pin.aba(model, data, q, v, tau), {}
    jac, gamma = np.vstack(rows), np.concatenate(drift)
    nc = jac.shape[0]
    kkt = np.block([[data.M, jac.T], [jac, np.zeros((nc, nc))]])
    sol = np.linalg.solve(kkt, np.concatenate([tau_full - data.nle, -gamma]))
    a, lam = sol[: model.nv], -sol[model.nv :]
    forces, i = {}, 0
    for f, n, rot in zip(frames, dims, rotations, strict=True):
        wrench = np.zeros(6)  # world-aligned, about the contact frame's origin
        wrench[:3] = rot @ lam[i : i + 3]
        if n == 6:
            wrench[3:] = rot @ lam[i + 3 : i + 6]
        forces[f] = wrench
        i += n
    return a, forces


def cone_violation(wrench: np.ndarray, rotation: np.ndarray, mu: float, foot: bool) -> float:
    """Largest violation [N or N m] of the contact cone of ``wrench`` (world-aligned)."""
    f = rotation.T @ wrench[:3]
    ft, fn = np.hypot(f[0], f[1]), f[2]
    worst = max(0.0, -fn, ft - mu * fn)
    if foot:
        tau = rotation.T @ wrench[3:]
        hx, hy = FOOT_HALF_SIZE
        worst = max(worst, abs(tau[0]) - hy * fn, abs(tau[1]) - hx * fn)
    return float(worst)


def check_plan(
    ctx: RobotContext,
    problem: Stage3Problem,
    t: np.ndarray,
    xs: np.ndarray,
    us: np.ndarray,
    *,
    kd: float,
    dt: float,
) -> FeasibilityReport:
    """Check the plan ``(t (N+1,), xs (N+1, nx), us (N, nu))`` of ``problem``."""
    model, nq = ctx.model, ctx.model.nq
    data = model.createData()
    defect, cone = 0.0, 0.0
    forces: dict[str, np.ndarray] = {}
    for k in range(len(us)):
        phase = problem.phases[problem.phase_at(t[k])]
        frames = [c.frame for c in phase.contacts]
        q, v = xs[k, :nq], xs[k, nq:]
        a, wrenches = contact_dynamics(model, data, q, v, us[k], frames, kd)
        v_next = v + dt * a
        x_next = np.concatenate([pin.integrate(model, q, dt * v_next), v_next])
        err = ctx.state.diff(x_next, xs[k + 1])
        defect = max(defect, float(np.abs(err).max()))
        for c in phase.contacts:
            forces.setdefault(c.frame, np.zeros((len(us), 6)))[k] = wrenches[c.frame]
            cone = max(
                cone,
                cone_violation(
                    wrenches[c.frame], np.asarray(c.rotation), c.mu, c.frame in g1.FOOT_FRAMES
                ),
            )
    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    qj = xs[:, 7:nq]
    pos_violation = float(max(0.0, (lo - qj).max(), (qj - hi).max()))
    vel_violation = float(max(0.0, (np.abs(xs[:, nq + 6 :]) - model.velocityLimit[6:]).max()))
    tau_violation = float(max(0.0, (np.abs(us) - ctx.effort).max())) if len(us) else 0.0
    margin = np.minimum(qj - lo, hi - qj).min(axis=1)

    min_d = np.full(len(t), np.inf)
    all_pairs = ctx.self_pairs + [pid for pid, _, _ in ctx.env_pairs]
    for k, tk in enumerate(t):
        allow = pair_allowances(ctx, problem.phases, tk)
        ids = [p for p in all_pairs if allow.get(p, 0.0) < np.inf]
        if ids:
            slack = np.array([allow.get(p, 0.0) for p in ids])
            min_d[k] = (pair_distances(ctx, xs[k, :nq], ids) + slack).min()
    penetration = float(max(0.0, -min_d.min()))

    checks = [
        (defect <= DEFECT_TOL, f"dynamics defect {defect:.2e} > {DEFECT_TOL:g}"),
        (pos_violation <= LIMIT_TOL, f"joint position limit violated by {pos_violation:.2e} rad"),
        (vel_violation <= LIMIT_TOL, f"joint velocity limit violated by {vel_violation:.2e} rad/s"),
        (tau_violation <= LIMIT_TOL, f"torque limit violated by {tau_violation:.2e} N m"),
        (cone <= CONE_TOL, f"contact force outside its cone by {cone:.2e}"),
        (penetration <= PENETRATION_TOL, f"penetration {penetration * 100:.1f} cm > 2.5 cm"),
    ]
    failed = [msg for ok, msg in checks if not ok]
    return FeasibilityReport(
        feasible=not failed,
        reason="; ".join(failed) if failed else "feasible",
        dynamics_defect=defect,
        max_penetration=penetration,
        joint_position_violation=pos_violation,
        joint_velocity_violation=vel_violation,
        torque_violation=tau_violation,
        cone_violation=cone,
        min_distance=min_d,
        joint_margin=margin,
        forces=forces,
    )
