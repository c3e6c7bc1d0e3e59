"""A plan resampled at the policy rate, in MuJoCo's conventions: what the env tracks.

Step k is time ``t_k = k · dt`` (k = 0..N, ``N = floor(duration / dt)``). States are
interpolated between knots (positions and velocities linearly, the base quaternion by
normalised lerp); joint torques, contact forces and the contact phase are held on the knot
interval ``[t_j, t_{j+1})`` that contains ``t_k``, as the dataset defines them.
End-effector and CoM references are the forward kinematics of the plan's ``q`` on the
nominal MuJoCo model, so the reference and the measurement come from one model.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from cwbp_gym.dataset import Plan
from cwbp_gym.robot import g1
from cwbp_gym.robot.g1 import END_EFFECTORS
from cwbp_gym.robot.state import pin_to_mj_qpos

__all__ = ["TRACKED_FRAMES", "Reference", "build_reference", "quat_to_matrix"]

#: Frames whose base-relative positions are tracked: hands, knees, feet. Every contact
#: array of the env is in `cwbp_gym.robot.END_EFFECTORS` order.
TRACKED_FRAMES: tuple[str, ...] = (*g1.PALM_FRAMES, *g1.KNEE_FRAMES, *g1.FOOT_FRAMES)


@dataclass(frozen=True, eq=False)
class Reference:
    """Reference arrays over the policy steps 0..N (shapes below, leading dim N + 1)."""

    plan_id: str
    n_steps: int  # N: the last step; an episode started at k runs N - k steps
    duration: float  # [s] plan duration
    qpos: np.ndarray  # (N+1, nq) MuJoCo qpos (base quaternion w, x, y, z)
    qvel: np.ndarray  # (N+1, nv) MuJoCo qvel (base linear velocity in world)
    rot: np.ndarray  # (N+1, 3, 3) base rotation, base -> world
    vel_base: np.ndarray  # (N+1, 6) base linear [m/s] and angular [rad/s] velocity, base frame
    com: np.ndarray  # (N+1, 3) [m] centre of mass, world
    ee_world: np.ndarray  # (N+1, 6, 3) [m] TRACKED_FRAMES positions, world
    ee_rel: np.ndarray  # (N+1, 6, 3) [m] the same relative to the base, in the base frame
    force: np.ndarray  # (N+1, 4, 3) [N] planned contact force on each END_EFFECTORS, world
    active: np.ndarray  # (N+1, 4) bool planned contact
    normal: np.ndarray  # (N+1, 4, 3) planned surface normal (zeros where inactive)
    phase: np.ndarray  # (N+1,) int contact phase
    progress: np.ndarray  # (N+1, 2) fraction of the plan and of the current phase elapsed
    lookahead: np.ndarray  # (N+1, L * 28) per offset: active (4), force / (m g) (12), normal (12)
    ee_window: np.ndarray  # (N+1, L * 6, 3) [m] TRACKED_FRAMES world positions per offset
    points: np.ndarray  # (N+1, 2 + 6 L, 3) [m] base position, CoM, then ee_window (world)
    rot2: np.ndarray  # (N+1, 2, 3) first two columns of ``rot``, as rows
    joints: np.ndarray  # (N+1, 2 nu) joint positions [rad] then velocities [rad/s]
    static: np.ndarray  # (N+1, 2 + L * 28) progress then lookahead (state-independent terms)
    tau: np.ndarray  # (N+1, nu) [N m] planned joint torques (zeros for a kinematic plan)


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in (w, x, y, z) order."""
    w, x, y, z = np.moveaxis(quat / np.linalg.norm(quat, axis=-1, keepdims=True), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _interpolate(plan: Plan, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(qpos (n, nq) MuJoCo order, v (n, nv) Pinocchio order, knot index j (n,))."""
    t = plan.t
    j = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
    i = np.minimum(j, len(t) - 2)
    w = np.clip((times - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)[:, None]
    q0, q1 = plan.q[i], plan.q[i + 1]
    quat1 = q1[:, 3:7] * np.where(np.sum(q0[:, 3:7] * q1[:, 3:7], 1, keepdims=True) < 0, -1, 1)
    q = (1 - w) * q0 + w * q1
    q[:, 3:7] = (1 - w) * q0[:, 3:7] + w * quat1
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    v = (1 - w) * plan.v[i] + w * plan.v[i + 1]
    return np.stack([pin_to_mj_qpos(x) for x in q]), v, j


def build_reference(
    plan: Plan,
    model: mujoco.MjModel,
    *,
    dt: float,
    root: int,
    ee_sites: np.ndarray,
    lookahead_steps: tuple[int, ...],
    weight: float,
    end_effectors: tuple[str, ...],
) -> Reference:
    """Resample ``plan`` every ``dt`` [s]; ``ee_sites`` are the site ids of `TRACKED_FRAMES`
    in ``model`` (nominal masses), ``weight`` [N] normalises look-ahead forces and
    ``end_effectors`` is the dataset layout's column order of the contact arrays."""
    n = int(np.floor(plan.duration / dt + 1e-9))
    times = np.arange(n + 1) * dt
    qpos, v, j = _interpolate(plan, times)
    rot = quat_to_matrix(qpos[:, 3:7])
    qvel = v.copy()
    qvel[:, 0:3] = np.einsum("kij,kj->ki", rot, v[:, 0:3])

    data = mujoco.MjData(model)
    com = np.empty((n + 1, 3))
    ee_world = np.empty((n + 1, len(ee_sites), 3))
    for k in range(n + 1):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        com[k] = data.subtree_com[root]
        ee_world[k] = data.site_xpos[ee_sites]
    ee_rel = np.einsum("kji,kfj->kfi", rot, ee_world - qpos[:, None, 0:3])

    jf = np.minimum(j, plan.n_knots - 2)  # forces live on the T - 1 intervals
    force = np.zeros((n + 1, len(END_EFFECTORS), 3))
    if plan.contact_forces is not None:
        for e, ee in enumerate(END_EFFECTORS):
            if ee in plan.contact_forces:
                force[:, e] = plan.contact_forces[ee][jf, 0:3]
    tau = np.zeros((n + 1, qpos.shape[1] - 7))
    if plan.tau is not None:
        tau[:] = plan.tau[jf]
    phase = plan.phase_index[j].astype(np.int64)
    cols = [end_effectors.index(ee) for ee in END_EFFECTORS]  # dataset column -> env order
    active = plan.active_contacts[phase][:, cols]
    normal = plan.contact_normals[phase][:, cols]

    starts = np.array([plan.t[np.argmax(plan.phase_index >= p)] for p in range(plan.n_phases)])
    ends = np.append(starts[1:], plan.duration)
    span = np.maximum(ends[phase] - starts[phase], dt)
    progress = np.stack(
        [times / plan.duration, np.clip((times - starts[phase]) / span, 0.0, 1.0)], axis=1
    )

    idx = np.minimum(np.arange(n + 1)[:, None] + np.asarray(lookahead_steps)[None, :], n)
    look = np.concatenate(
        [
            active[idx].astype(float),
            (force[idx] / weight).reshape(*idx.shape, -1),
            normal[idx].reshape(*idx.shape, -1),
        ],
        axis=2,
    )  # (N+1, L, 28)
    window = ee_world[idx].reshape(n + 1, -1, 3)
    nu = qpos.shape[1] - 7
    return Reference(
        plan_id=plan.job_id,
        n_steps=n,
        duration=plan.duration,
        qpos=qpos,
        qvel=qvel,
        rot=rot,
        vel_base=v[:, 0:6],
        com=com,
        ee_world=ee_world,
        ee_rel=ee_rel,
        force=force,
        active=active,
        normal=normal,
        phase=phase,
        progress=progress,
        lookahead=look.reshape(n + 1, -1),
        ee_window=window,
        points=np.concatenate([qpos[:, None, 0:3], com[:, None], window], axis=1),
        rot2=np.ascontiguousarray(np.swapaxes(rot[:, :, :2], 1, 2)),
        joints=np.concatenate([qpos[:, 7:], qvel[:, 6 : 6 + nu]], axis=1),
        static=np.concatenate([progress, look.reshape(n + 1, -1)], axis=1),
        tau=tau,
    )
