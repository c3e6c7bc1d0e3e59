"""The independent feasibility check of a whole-body plan (issue: Stage 3, item 4).

Recomputed from the plan's arrays with Pinocchio and coal only — never from the solver's
report:

* dynamics defect ``max_k ‖x_{k+1} ⊖ f(x_k, u_k)‖∞`` with ``f`` the contact-constrained
  forward dynamics (rigid contacts with Stage 3's Baumgarte gains against the scheduled
  contact placements; feet constrain the sole frame's spatial acceleration, palms/knees
  the point's classical acceleration), Euler-integrated — solved here from the KKT system
  ``[M Jᵀ; J 0] [a; −λ] = [S τ − b; −J̇v − k_p e − k_d J v]``;
* every held contact frame within ``CONTACT_TOL`` of its surface's plane and within
  ``SLIP_TOL`` of its scheduled target along the surface; a held palm's hand box no
  deeper than ``HAND_DEPTH_TOL`` in any obstacle;
* joint position, velocity and torque limits (violation ≤ ``LIMIT_TOL``);
* contact forces inside their cones: true Coulomb cones ``‖f_t‖ ≤ μ f_n``, unilateral
  ``f_n ≥ 0`` and, for feet, the centre of pressure inside the sole rectangle (violation
  ≤ ``CONE_TOL``);
* the largest penetration over every refined self-collision pair and every robot–obstacle
  pair ≤ 2.5 cm, at every knot: none is exempt, a contact's own hand or sole box against
  the obstacle it stands or leans on included (flush there, so it measures how far the
  box is turned or pushed into it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from cwbp_gym.robot import g1
from cwbp_planner.stage3.collision_residual import pair_distances
from cwbp_planner.stage3.problem import (
    FOOT_HALF_SIZE,
    RobotContext,
    Stage3Problem,
    contact_primitives,
)
from cwbp_planner.stage3.tolerances import (
    CONE_TOL,
    CONTACT_TOL,
    DEFECT_TOL,
    HAND_DEPTH_TOL,
    LIMIT_TOL,
    PENETRATION_TOL,
    SLIP_TOL,
)

if TYPE_CHECKING:
    from cwbp_planner.stage3.config import Stage3Config
    from cwbp_planner.stage3.csqp import Stage3Result


__all__ = [
    "CONE_TOL",
    "CONTACT_TOL",
    "DEFECT_TOL",
    "HAND_DEPTH_TOL",
    "LIMIT_TOL",
    "PENETRATION_TOL",
    "SLIP_TOL",
    "check_plan",
    "check_result",
    "criteria",
    "violation",
]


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
    contact_offset: float = 0.0  # [m] largest distance of a held contact frame off its surface
    contact_slip: float = 0.0  # [m] largest distance along its surface from its target
    hand_depth: float = 0.0  # [m] deepest a held palm's hand box reaches into an obstacle
    #: Per knot (N + 1,): smallest signed distance [m] and smallest joint-limit margin [rad].
    min_distance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_margin: np.ndarray = field(default_factory=lambda: np.zeros(0))
    forces: dict[str, np.ndarray] = field(default_factory=dict)


def contact_dynamics(model, data, q, v, tau, contacts, gains: tuple[float, float]):
    """Constrained forward dynamics with crocoddyl's Baumgarte stabilisation: a held
    contact's acceleration is ``−k_p e − k_d ν`` with ``e`` its placement error against
    its target (feet: ``log6(M_ref⁻¹ M)`` in the sole frame; palms/knees: ``p − p_ref``,
    world-aligned) and ``ν`` its velocity. ``contacts``: `SurfaceContact` (or any object
    with ``frame``, ``position`` (3,) [m] and ``rotation`` (3, 3)); ``gains``: ``(k_p
    [1/s²], k_d [1/s])``. Returns ``(a (nv,), {frame: world wrench (6,)})``."""
    kp, kd = float(gains[0]), float(gains[1])
    pin.computeAllTerms(model, data, q, v)
    pin.updateFramePlacements(model, data)
    rows, drift, dims = [], [], []
    rotations = []
    for c in contacts:
        fid = model.getFrameId(c.frame)
        if c.frame in g1.FOOT_FRAMES:  # 6D: spatial acceleration and twist in the sole frame
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            acc = pin.getFrameAcceleration(model, data, fid, pin.LOCAL).vector
            vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL).vector
            if kp:
                ref = pin.SE3(np.asarray(c.rotation, float), np.asarray(c.position, float))
                acc = acc + kp * pin.log6(ref.actInv(data.oMf[fid])).vector
            n = 6
        else:  # 3D: classical acceleration of the point, world-aligned
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            acc = pin.getFrameClassicalAcceleration(
                model, data, fid, pin.LOCAL_WORLD_ALIGNED
            ).linear
            vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear
            if kp:
                acc = acc + kp * (data.oMf[fid].translation - np.asarray(c.position, float))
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
    for c, n, rot in zip(contacts, dims, rotations, strict=True):
        wrench = np.zeros(6)  # world-aligned, about the contact frame's origin
        wrench[:3] = rot @ lam[i : i + 3]
        if n == 6:
            wrench[3:] = rot @ lam[i + 3 : i + 6]
        forces[c.frame] = wrench
        i += n
    return a, forces


def cone_violation(wrench: np.ndarray, rotation: np.ndarray, mu: float, foot: bool) -> float:
    """Largest violation [N or N m] of the contact cone of ``wrench`` (world-aligned):
    the largest of its `cone_values`, 0 inside."""
    return float(max(0.0, *cone_values(wrench, rotation, mu, foot)))


def cone_values(wrench: np.ndarray, rotation: np.ndarray, mu: float, foot: bool) -> list[float]:
    """The check's cone rows of a world-aligned ``wrench`` (6,) on a surface of
    ``rotation`` (its normal the third column) and friction ``mu``, > 0 outside the cone
    [N, N m]: unilateral ``−f_n``, Coulomb ``‖f_t‖ − μ f_n`` and, for a foot, the centre
    of pressure ``|τ_x| − h_y f_n``, ``|τ_y| − h_x f_n``."""
    f = rotation.T @ wrench[:3]
    ft, fn = float(np.hypot(f[0], f[1])), float(f[2])
    values = [-fn, ft - mu * fn]
    if foot:
        tau = rotation.T @ wrench[3:]
        hx, hy = FOOT_HALF_SIZE
        values += [float(abs(tau[0]) - hy * fn), float(abs(tau[1]) - hx * fn)]
    return values


def cone_rows(wrench: np.ndarray, rotation: np.ndarray, mu: float, foot: bool):
    """`cone_values` with their gradients in ``wrench``: a list of (gradient (6,), value)."""
    r = rotation
    f = r.T @ wrench[:3]
    ft = float(np.hypot(f[0], f[1]))
    tangent = np.array([f[0] / ft, f[1] / ft, 0.0]) if ft > 1e-12 else np.zeros(3)
    grads = [
        np.r_[r @ np.array([0.0, 0.0, -1.0]), np.zeros(3)],
        np.r_[r @ (tangent - np.array([0.0, 0.0, mu])), np.zeros(3)],
    ]
    if foot:
        tau = r.T @ wrench[3:]
        hx, hy = FOOT_HALF_SIZE
        for axis, half in ((0, hy), (1, hx)):
            e = np.zeros(3)
            e[axis] = np.sign(tau[axis])
            grads.append(np.r_[r @ np.array([0.0, 0.0, -half]), r @ e])
    return list(zip(grads, cone_values(wrench, rotation, mu, foot), strict=True))


def checked_pairs(ctx: RobotContext) -> list[int]:
    """Every pair id the check measures: the robot's self pairs and robot-obstacle pairs."""
    return ctx.self_pairs + [pid for pid, _, _ in ctx.env_pairs]


def joint_margins(model, q: np.ndarray) -> np.ndarray:
    """Per row of ``q`` (T, nq): the smallest distance [rad] of a joint from its limits
    (negative beyond one)."""
    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    qj = np.asarray(q)[:, 7:]
    return np.minimum(qj - lo, hi - qj).min(axis=1)


def check_plan(
    ctx: RobotContext,
    problem: Stage3Problem,
    t: np.ndarray,
    xs: np.ndarray,
    us: np.ndarray,
    *,
    gains: tuple[float, float],
    dt: float,
) -> FeasibilityReport:
    """Check the plan ``(t (N+1,), xs (N+1, nx), us (N, nu))`` of ``problem``, its
    dynamics with the contact models' Baumgarte ``gains`` ``(k_p [1/s²], k_d [1/s])``."""
    model, nq = ctx.model, ctx.model.nq
    data = model.createData()
    defect, cone, off_plane, slip = 0.0, 0.0, 0.0, 0.0
    forces: dict[str, np.ndarray] = {}
    for k in range(len(us)):
        phase = problem.phases[problem.phase_at(t[k])]
        q, v = xs[k, :nq], xs[k, nq:]
        a, wrenches = contact_dynamics(model, data, q, v, us[k], phase.contacts, gains)
        for c in phase.contacts:  # data holds this knot's frame placements
            e = data.oMf[model.getFrameId(c.frame)].translation - np.asarray(c.position)
            normal = np.asarray(c.rotation)[:, 2]
            off_plane = max(off_plane, abs(float(e @ normal)))
            slip = max(slip, float(np.linalg.norm(e - (e @ normal) * normal)))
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
    margin = joint_margins(model, xs[:, :nq])

    # One distance query per knot serves the penetration and the held hands' depth.
    min_d = np.full(len(t), np.inf)
    all_pairs = checked_pairs(ctx)
    hands = {f: contact_primitives(f) for f in g1.PALM_FRAMES}
    hand_depth = 0.0
    if all_pairs:
        column = {pid: i for i, pid in enumerate(all_pairs)}
        for k in range(len(t)):
            d = pair_distances(ctx, xs[k, :nq], all_pairs)
            min_d[k] = d.min()
            held = [c.frame for c in problem.phases[problem.phase_at(t[k])].contacts]
            rows = [
                column[pid]
                for pid, prim, _ in ctx.env_pairs
                if any(prim in hands.get(f, ()) for f in held)
            ]
            if rows:
                hand_depth = max(hand_depth, -float(d[rows].min()))
    penetration = float(max(0.0, -min_d.min()))

    report = FeasibilityReport(
        feasible=False,
        reason="",
        dynamics_defect=defect,
        max_penetration=penetration,
        joint_position_violation=pos_violation,
        joint_velocity_violation=vel_violation,
        torque_violation=tau_violation,
        cone_violation=cone,
        contact_offset=off_plane,
        contact_slip=slip,
        hand_depth=hand_depth,
        min_distance=min_d,
        joint_margin=margin,
        forces=forces,
    )
    failed = [msg for value, tol, msg in criteria(report) if not value <= tol]
    report.feasible = not failed
    report.reason = "; ".join(failed) if failed else "feasible"
    return report


def criteria(report: FeasibilityReport) -> list[tuple[float, float, str]]:
    """The check's acceptance table: ``(measured value, tolerance, reason if above)`` for
    every criterion of a plan's report (the plan is feasible when every value ≤ its
    tolerance)."""
    r = report
    return [
        (
            r.dynamics_defect,
            DEFECT_TOL,
            f"dynamics defect {r.dynamics_defect:.2e} > {DEFECT_TOL:g}",
        ),
        (
            r.joint_position_violation,
            LIMIT_TOL,
            f"joint position limit violated by {r.joint_position_violation:.2e} rad",
        ),
        (
            r.joint_velocity_violation,
            LIMIT_TOL,
            f"joint velocity limit violated by {r.joint_velocity_violation:.2e} rad/s",
        ),
        (r.torque_violation, LIMIT_TOL, f"torque limit violated by {r.torque_violation:.2e} N m"),
        (r.cone_violation, CONE_TOL, f"contact force outside its cone by {r.cone_violation:.2e}"),
        (
            r.max_penetration,
            PENETRATION_TOL,
            f"penetration {r.max_penetration * 100:.1f} cm > {PENETRATION_TOL * 100:g} cm",
        ),
        (
            r.contact_offset,
            CONTACT_TOL,
            f"a held contact {r.contact_offset * 100:.1f} cm off its surface"
            f" > {CONTACT_TOL * 100:g} cm",
        ),
        (
            r.contact_slip,
            SLIP_TOL,
            f"a held contact {r.contact_slip * 100:.1f} cm along its surface from its target"
            f" > {SLIP_TOL * 100:g} cm",
        ),
        (
            r.hand_depth,
            HAND_DEPTH_TOL,
            f"a held palm's hand {r.hand_depth * 100:.1f} cm inside an obstacle"
            f" > {HAND_DEPTH_TOL * 100:g} cm",
        ),
    ]


def check_result(
    ctx: RobotContext, problem: Stage3Problem, result: Stage3Result, cfg: Stage3Config
) -> FeasibilityReport:
    """The independent feasibility check of a Stage-3 result."""
    return check_plan(
        ctx, problem, result.t, result.xs, result.us, gains=cfg.contact_gains, dt=cfg.dt
    )


def violation(report: FeasibilityReport) -> float:
    """How far a plan is from feasible: its worst violation over its tolerance (0 when
    feasible, above 1 otherwise)."""
    if report.feasible:
        return 0.0
    return max(1.0 + 1e-9, *(value / tol for value, tol, _ in criteria(report)))
