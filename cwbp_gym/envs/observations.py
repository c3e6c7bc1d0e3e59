"""Observation terms (paper §IV-E) as small pure functions, and the documented layout.

Frames: "base frame" is the pelvis frame; ``R`` (3, 3) maps base to world. Errors are
reference minus measurement. The policy group reads noisy proprioception (Table I noise is
added to base velocities, projected gravity and joint states, and so to the errors built
from them); the critic group holds the same terms without noise plus privileged contact
forces and locations.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from cwbp_gym.envs.arrays import namespace, relu
from cwbp_gym.envs.config import ObservationConfig

Array = Any  # a NumPy array or a torch tensor (see `cwbp_gym.envs.arrays`)

#: The `Reference` fields `observe` reads at the current step.
REFERENCE_KEYS: tuple[str, ...] = ("points", "rot2", "vel_base", "joints", "ee_rel", "static")

__all__ = [
    "REFERENCE_KEYS",
    "ObsTerm",
    "base_orientation_error",
    "critic_terms",
    "in_base",
    "layout",
    "noise_slots",
    "observe",
    "obstacle_distance",
    "policy_terms",
    "projected_gravity",
]


def in_base(points: np.ndarray, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World points (n, 3) [m] relative to the base position ``p`` (3,), in the base frame."""
    return (points - p) @ R


def base_orientation_error(R: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """(6,) first two columns of ``R^T R_ref`` (continuous 6D rotation error; identity:
    (1, 0, 0, 0, 1, 0))."""
    return (R.T @ R_ref)[:, :2].ravel(order="F")


def projected_gravity(R: np.ndarray) -> np.ndarray:
    """(3,) unit gravity direction in the base frame, ``R^T (0, 0, -1)``."""
    return -R[2]


def obstacle_distance(points: Array, A: Array, b: Array, n_faces: int, max_range: float) -> Array:
    """(..., n) signed distance [m] of each point (..., n, 3) to the nearest obstacle,
    clipped to ±``max_range``. Obstacle i is ``A x <= b`` over rows ``i·F .. (i+1)·F``
    (F = ``n_faces``; shorter obstacles are padded with never-active faces ``0 x <= 1e9``).

    Inside: the largest face value (exact). Outside: the norm of the positive face values,
    exact for boxes and in the face regions of any polytope. Both at once:
    ``|max(s, 0)| + min(max_j s_j, 0)``.
    """
    xp = namespace(points)
    if A.shape[0] == 0:
        return points[..., 0] * 0.0 + max_range
    s = points @ A.T - b
    s = s.reshape((*s.shape[:-1], -1, n_faces))  # (..., n, n_obstacles, F)
    inside = xp.amax(s, axis=-1)
    pos = relu(s)
    d = xp.sqrt((pos * pos).sum(-1)) + (inside - relu(inside))  # + min(inside, 0)
    return xp.clip(xp.amin(d, axis=-1), -max_range, max_range)


def _flat(x: Array, dims: int) -> Array:
    """Merge the last ``dims`` axes of ``x``."""
    return x.reshape((*x.shape[: x.ndim - dims], -1))


def observe(
    *,
    p: Array,
    R: Array,
    qvel: Array,
    q: Array,
    com: Array,
    frames: Array,
    contacts: Array,
    ref: Mapping[str, Array],
    action: Array,
    torques: Array,
    obstacle: tuple[Array, Array, int, float],
    weight: float,
) -> tuple[Array, dict[str, Array]]:
    """The clean critic vector (..., 482 by default; the policy group is its first
    `policy_terms` entries before noise) and the quantities the rewards reuse.

    State (leading shape ``...``): base position ``p`` (3) [m] and rotation ``R`` (3, 3)
    (base -> world), ``qvel`` (nv) (base linear velocity in world), joint positions ``q``
    (nu) [rad], robot CoM ``com`` (3) [m], the planning frames ``frames`` (7, 3) [m]
    (torso first, then `TRACKED_FRAMES`), the end-effector contact sensors ``contacts``
    (4, 7) (found, force on the environment [N], position [m]), the previous residual
    ``action`` (nu) and the torque history ``torques`` (H, nu). ``ref``: the reference at
    the current step, keys of `Reference` (``points``, ``rot2``, ``vel_base``, ``joints``,
    ``ee_rel``, ``static``). ``obstacle``: ``(A, b, n_faces, range)`` of
    `obstacle_distance`; ``weight`` [N] the robot's m g.
    """
    xp = namespace(p)
    meas = xp.concatenate(
        [
            (qvel[..., None, 0:3] @ R)[..., 0, :],  # R^T v: base frame
            qvel[..., 3:6],
            -R[..., 2, :],  # R^T (0, 0, -1)
            q,
            qvel[..., 6:],
        ],
        axis=-1,
    )
    found = contacts[..., 0] > 0.0
    found_f = found + 0.0 * contacts[..., 0]  # as a float array of the state's dtype
    force = -contacts[..., 1:4]  # the sensor reports the robot's force on the environment
    # every world point the terms need, in the base frame, in one product:
    # [ref base, ref CoM, look-ahead ee (6 L)] + [CoM, tracked ee (6), contacts (4)]
    pts = xp.concatenate(
        [ref["points"], com[..., None, :], frames[..., 1:, :], contacts[..., 4:7]], axis=-2
    )
    base = (pts - p[..., None, :]) @ R
    n = ref["points"].shape[-2]
    com_err = base[..., 1, :] - base[..., n, :]
    ee_err = _flat(ref["ee_rel"] - base[..., n + 1 : n + 7, :], 2)
    joint_err = ref["joints"] - meas[..., 9:]
    A, b, n_faces, max_range = obstacle
    critic = xp.concatenate(
        [
            base[..., 0, :],
            _flat(ref["rot2"] @ R, 2),
            ref["vel_base"] - meas[..., 0:6],
            com_err,
            joint_err,
            ee_err,
            meas,
            action,
            _flat(torques, 2),
            obstacle_distance(frames, A, b, n_faces, max_range),
            ref["static"],
            _flat(base[..., 2:n, :], 2),
            _flat(force, 2) / weight,
            _flat(base[..., n + 7 :, :] * found_f[..., None], 2),
            found_f,
        ],
        axis=-1,
    )
    nu = q.shape[-1]
    return critic, {"R": R, "q_err": joint_err[..., :nu], "com_err": com_err,
                    "ee_err": ee_err, "force": force, "found": found}  # fmt: skip


@dataclass(frozen=True)
class ObsTerm:
    """One slice of an observation vector."""

    name: str
    size: int
    unit: str
    doc: str


def policy_terms(nu: int, cfg: ObservationConfig) -> tuple[ObsTerm, ...]:
    """The policy group's terms in vector order (sizes for ``nu`` joints)."""
    L, H = len(cfg.lookahead_steps), cfg.torque_history
    return (
        ObsTerm("base_pos_error", 3, "m", "reference minus base position, base frame"),
        ObsTerm("base_ori_error", 6, "-", "first two columns of R^T R_ref"),
        ObsTerm(
            "base_vel_error",
            6,
            "m/s, rad/s",
            "reference minus (noisy) base linear, angular velocity, base frame",
        ),
        ObsTerm("com_error", 3, "m", "reference minus centre of mass, base frame"),
        ObsTerm("joint_pos_error", nu, "rad", "reference minus (noisy) joint positions"),
        ObsTerm("joint_vel_error", nu, "rad/s", "reference minus (noisy) joint velocities"),
        ObsTerm(
            "ee_pos_error",
            18,
            "m",
            "base-relative reference minus base-relative position "
            "of left/right palm, knee, foot (x, y, z each), base frame",
        ),
        ObsTerm("base_lin_vel", 3, "m/s", "noisy base linear velocity, base frame"),
        ObsTerm("base_ang_vel", 3, "rad/s", "noisy base angular velocity, base frame"),
        ObsTerm("projected_gravity", 3, "-", "noisy gravity direction, base frame"),
        ObsTerm("joint_pos", nu, "rad", "noisy joint positions"),
        ObsTerm("joint_vel", nu, "rad/s", "noisy joint velocities"),
        ObsTerm("last_action", nu, "-", "previous residual action (clipped)"),
        ObsTerm(
            "torque_history",
            H * nu,
            "-",
            f"applied joint torques / effort limit, last {H} policy steps, newest first",
        ),
        ObsTerm(
            "obstacle_distance",
            7,
            "m",
            "signed distance of torso, palms, knees, feet to "
            f"the nearest testbed obstacle, clipped to ±{cfg.obstacle_range}",
        ),
        ObsTerm("phase_progress", 2, "-", "elapsed fraction of the plan, of the contact phase"),
        ObsTerm(
            "lookahead_contacts",
            L * 28,
            "-, m g, -",
            f"per look-ahead offset {cfg.lookahead_steps} steps: planned contact flags (4: "
            "left/right foot, left/right palm), contact forces / (m g) (12, world), "
            "surface normals (12, world)",
        ),
        ObsTerm(
            "lookahead_ee",
            L * 18,
            "m",
            "per look-ahead offset: reference palm, knee, foot "
            "positions relative to the current base, base frame",
        ),
    )


def critic_terms(nu: int, cfg: ObservationConfig) -> tuple[ObsTerm, ...]:
    """The critic group: the policy terms without noise, then privileged contact terms."""
    return (
        *policy_terms(nu, cfg),
        ObsTerm(
            "contact_force",
            12,
            "m g",
            "measured contact force on each of left/right foot, left/right palm / (m g), world",
        ),
        ObsTerm(
            "contact_pos",
            12,
            "m",
            "force-weighted contact location of each end "
            "effector relative to the base, base frame (0 without contact)",
        ),
        ObsTerm("contact_state", 4, "-", "1 where the end effector touches the testbed"),
    )


def layout(terms: tuple[ObsTerm, ...]) -> dict[str, slice]:
    """Term name -> slice of the vector."""
    out, start = {}, 0
    for t in terms:
        out[t.name] = slice(start, start + t.size)
        start += t.size
    return out


def noise_slots(structure: dict[str, slice], nu: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the noise of the measured vector ``[v_b (3), w_b (3), g (3), q (nu), qd (nu)]``
    goes: ``(plus_idx, minus_idx, minus_src)``: it is added to the proprioceptive slots and
    subtracted from the error slots built from it."""
    plus = np.concatenate(
        [
            np.arange(structure[n].start, structure[n].stop)
            for n in ("base_lin_vel", "base_ang_vel", "projected_gravity", "joint_pos", "joint_vel")
        ]
    )
    minus = np.concatenate(
        [
            np.arange(structure[n].start, structure[n].stop)
            for n in ("base_vel_error", "joint_pos_error", "joint_vel_error")
        ]
    )
    src = np.concatenate([np.arange(6), 9 + np.arange(2 * nu)])
    return plus, minus, src
