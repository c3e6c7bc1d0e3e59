"""Stage-3 initialisation (paper §IV-D): inverse kinematics at the contact-sequence
targets gives nominal joint configurations, interpolated into the IK reference states.

Key postures sit at the phase *boundaries*: the posture at boundary i holds the frames in
contact in both phase i-1 and phase i on their targets (feet also at their surface
orientation), places the free frames at their guide positions, and puts the centre of
mass over the feet that support both phases (quasi-static balance at lift-off). Within
phase i the reference moves from boundary i to boundary i+1 along the configuration
manifold (``pinocchio.interpolate``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cwbp_gym.robot import g1


@dataclass(frozen=True, kw_only=True)
class IKTask:
    """Targets of one IK solve. Positions [m] and rotations in the world frame."""

    positions: Mapping[str, np.ndarray]
    position_weights: Mapping[str, float]
    rotations: Mapping[str, np.ndarray]
    com_xy: np.ndarray | None = None  # (2,) [m]
    com_weight: float = 10.0


def solve_ik(
    model,
    q_init: np.ndarray,
    task: IKTask,
    *,
    iterations: int = 100,
    damping: float = 1e-3,
    posture_weight: float = 1e-2,
    tol: float = 1e-6,
) -> tuple[np.ndarray, float]:
    """Damped least-squares IK within joint limits. Returns ``(q (nq,), residual norm)``.

    Each iteration solves ``min Σ w_i ‖J_i dq + e_i‖² + posture_weight ‖dq_joints‖²
    + damping ‖dq‖²`` and clamps joints to their limits.
    """
    data = model.createData()
    q = q_init.copy()
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    ids = {f: model.getFrameId(f) for f in {*task.positions, *task.rotations}}
    err_norm = np.inf
    for _ in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data, q)
        rows, errs = [], []
        for f, p in task.positions.items():
            w = np.sqrt(task.position_weights.get(f, 1.0))
            jac = pin.getFrameJacobian(model, data, ids[f], pin.LOCAL_WORLD_ALIGNED)[:3]
            rows.append(w * jac)
            errs.append(w * (data.oMf[ids[f]].translation - np.asarray(p)))
        for f, rot in task.rotations.items():
            jac = pin.getFrameJacobian(model, data, ids[f], pin.LOCAL_WORLD_ALIGNED)[3:]
            err = pin.log3(data.oMf[ids[f]].rotation @ np.asarray(rot).T)
            rows.append(10.0 * jac)
            errs.append(10.0 * err)
        if task.com_xy is not None:
            com = pin.centerOfMass(model, data, q)
            jcom = pin.jacobianCenterOfMass(model, data, q)
            w = np.sqrt(task.com_weight)
            rows.append(w * jcom[:2])
            errs.append(w * (com[:2] - task.com_xy))
        jac, err = np.vstack(rows), np.concatenate(errs)
        err_norm = float(np.linalg.norm(err))
        if err_norm < tol:
            break
        reg = damping * np.eye(model.nv)
        reg[6:, 6:] += posture_weight * np.eye(model.nv - 6)
        dq = -np.linalg.solve(jac.T @ jac + reg, jac.T @ err)
        q = pin.integrate(model, q, dq)
        q[7:] = np.clip(q[7:], lo[7:], hi[7:])
    return q, err_norm


@dataclass(frozen=True, kw_only=True)
class BoundaryContacts:
    """Frames held at a phase boundary: {frame: (position (3,), rotation (3, 3))}."""

    held: Mapping[str, tuple[np.ndarray, np.ndarray]]

    def support_xy(self) -> np.ndarray | None:
        """Centroid (2,) [m] of the held feet (None when no foot is held)."""
        feet = [p for f, (p, _) in self.held.items() if f in g1.FOOT_FRAMES]
        return np.mean(feet, axis=0)[:2] if feet else None


def boundary_posture(
    model,
    q_init: np.ndarray,
    contacts: BoundaryContacts,
    guide: Mapping[str, np.ndarray],
    *,
    free_weight: float = 0.1,
    torso_weight: float = 0.05,
) -> tuple[np.ndarray, float]:
    """IK posture at a phase boundary: held frames on target, free frames at the guide,
    CoM over the held feet."""
    positions, weights, rotations = {}, {}, {}
    for f, p in guide.items():
        positions[f] = np.asarray(p)
        weights[f] = torso_weight if f == "torso" else free_weight
    for f, (p, rot) in contacts.held.items():
        positions[f], weights[f] = np.asarray(p), 100.0
        if f in g1.FOOT_FRAMES:
            rotations[f] = np.asarray(rot)
    task = IKTask(
        positions=positions,
        position_weights=weights,
        rotations=rotations,
        com_xy=contacts.support_xy(),
    )
    return solve_ik(model, q_init, task)


def interpolated_reference(
    model, boundary_times: np.ndarray, postures: list[np.ndarray]
) -> Callable[[float], np.ndarray]:
    """State reference x(t) (nq + nv,): postures interpolated between boundaries, with the
    finite-difference velocity of that interpolation."""
    times = np.asarray(boundary_times, dtype=float)

    def reference(t: float) -> np.ndarray:
        i = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
        span = times[i + 1] - times[i]
        s = float(np.clip((t - times[i]) / span, 0.0, 1.0))
        smooth = 3 * s**2 - 2 * s**3  # zero velocity at the boundaries
        q = pin.interpolate(model, postures[i], postures[i + 1], smooth)
        dsmooth = (6 * s - 6 * s**2) / span
        v = pin.difference(model, postures[i], postures[i + 1]) * dsmooth
        return np.concatenate([q, v])

    return reference


def schedule_reference(
    model,
    q0: np.ndarray,
    phases,
    guide: Callable[[float], Mapping[str, np.ndarray]],
    *,
    samples_per_phase: int = 2,
) -> tuple[Callable[[float], np.ndarray], list[np.ndarray], float]:
    """IK reference of a contact schedule: key postures at every phase boundary (frames in
    contact on both sides held, CoM over the shared feet) and at ``samples_per_phase - 1``
    interior times of each phase (the phase's contacts held, CoM over its feet).

    ``phases``: sequence of `Stage3Phase`. Returns ``(x_ref(t), postures, worst IK
    residual)``; the first posture is ``q0``.
    """
    times, postures, worst = [0.0], [np.asarray(q0, dtype=float)], 0.0
    start = 0.0
    for i, phase in enumerate(phases):
        held_now = {
            c.frame: (np.asarray(c.position), np.asarray(c.rotation)) for c in phase.contacts
        }
        for j in range(1, samples_per_phase):
            t = start + phase.duration * j / samples_per_phase
            q, err = boundary_posture(
                model, postures[-1], BoundaryContacts(held=held_now), guide(t)
            )
            times.append(t), postures.append(q)
            worst = max(worst, err)
        end = start + phase.duration
        if i + 1 < len(phases):
            nxt = {c.frame for c in phases[i + 1].contacts}
            held = {f: v for f, v in held_now.items() if f in nxt}
        else:
            held = held_now
        g = dict(guide(end))
        for f, (p, _) in held_now.items():
            g.setdefault(f, p)
        q, err = boundary_posture(model, postures[-1], BoundaryContacts(held=held), g)
        times.append(end), postures.append(q)
        worst = max(worst, err)
        start = end
    return interpolated_reference(model, np.asarray(times), postures), postures, worst
