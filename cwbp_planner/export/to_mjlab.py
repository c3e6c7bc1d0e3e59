"""mjlab motion npz, one file per plan: the motion ``Mjlab-Tracking-Flat-Unitree-G1`` tracks.

mjlab's ``MotionLoader`` (``src/mjlab/tasks/tracking/mdp/commands.py``) reads six arrays
and casts them to float32; its converter ``src/mjlab/scripts/csv_to_npz.py`` writes them
with ``fps``, one frame per 50 Hz policy step, from its robot entity's state:

=================  ==============  ====================================================
key                shape, dtype    value at frame k (time k·dt)
=================  ==============  ====================================================
``fps``            (1,) f8         1 / dt [Hz], 50 for the envs' 20 ms policy step
``joint_pos``      (K, 29) f4      [rad] the 29 G1 joints in `g1.JOINT_NAMES` order
``joint_vel``      (K, 29) f4      [rad/s]
``body_pos_w``     (K, B, 3) f4    [m] body frame origins (MuJoCo ``xpos``), world
``body_quat_w``    (K, B, 4) f4    body orientations (``xquat``), (w, x, y, z)
``body_lin_vel_w`` (K, B, 3) f4    [m/s] velocity of each body frame origin, world axes
``body_ang_vel_w`` (K, B, 3) f4    [rad/s] body angular velocity, world axes
``joint_names``    (29,) str       column names of ``joint_pos`` (extra; mjlab ignores it)
``body_names``     (B,) str        `MJLAB_BODIES` (extra; mjlab ignores it)
=================  ==============  ====================================================

Positions are the plan resampled as the envs resample it
(`cwbp_gym.envs.reference.build_reference`, with the envs' policy step dt: K = floor(duration
/ dt) + 1 frames, joints and base position interpolated linearly between knots, the base
quaternion by normalised lerp). Velocities are the plan's own velocities as its integrator
holds them: a plan steps ``q_{j+1} = q_j ⊕ v_{j+1}·(t_{j+1} − t_j)`` (semi-implicit Euler,
`cwbp_planner.stage3.feasibility`), so on (t_j, t_{j+1}] its joints move at v_{j+1}, and
frame k takes v_i of the first knot t_i ≥ k·dt (at a knot, the plan's v there). That is the
derivative of the exported positions, which a linear interpolation of v (what the envs'
reference tracks) is not: they differ by up to |v_{j+1} − v_j| / 2. Body velocities follow
from these through MuJoCo's ``cvel``, converted as mjlab's ``EntityData.body_link_vel_w``
converts them.

The bodies (B = 30) are those of mjlab's G1: the pelvis and every link moved by one of the 29
joints, in MuJoCo body order; the URDF's fixed links (head, IMUs, cameras, rubber hands, ...)
that this project's model keeps as bodies are left out, since mjlab indexes this axis with its
own body indices. Joints the dataset's model locks (waist roll and pitch by default) are
written at their locked angle, 0, with zero velocity.
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from cwbp_gym.dataset import Plan, RobotLayout
from cwbp_gym.envs.config import SimConfig
from cwbp_gym.envs.reference import TRACKED_FRAMES, build_reference
from cwbp_gym.errors import DatasetError
from cwbp_gym.robot import g1
from cwbp_gym.robot.mujoco_model import build_mujoco_model
from cwbp_gym.robot.state import pin_to_mj_qpos

if TYPE_CHECKING:
    from tqdm import tqdm

    from cwbp_planner.export import Selection

__all__ = [
    "COM_TOLERANCE",
    "MOTION_KEYS",
    "check_kinematics",
    "check_out",
    "mjlab_bodies",
    "motion_arrays",
    "motion_file",
    "write",
]

#: [m] largest difference between a plan's stored CoM and this G1's CoM at its knots.
COM_TOLERANCE = 1e-6

_KNOT_TIME_TOL = 1e-9  # [s] a frame this close to a knot is at the knot

#: The arrays mjlab's MotionLoader reads, in its order.
MOTION_KEYS: tuple[str, ...] = (
    "joint_pos",
    "joint_vel",
    "body_pos_w",
    "body_quat_w",
    "body_lin_vel_w",
    "body_ang_vel_w",
)


@cache
def _moving_links() -> frozenset[str]:
    """Links of the G1 URDF that a non-fixed joint moves (its child links)."""
    root = ET.fromstring(g1.urdf_text())
    return frozenset(
        j.find("child").get("link") for j in root.iter("joint") if j.get("type") != "fixed"
    )


def mjlab_bodies(model: mujoco.MjModel) -> tuple[np.ndarray, tuple[str, ...]]:
    """(body ids (B,), names (B,)) of mjlab's G1 bodies in ``model``, in its body order."""
    moving = _moving_links()
    ids = [
        b
        for b in range(1, model.nbody)
        if model.body(b).name == g1.ROOT_BODY or model.body(b).name in moving
    ]
    return np.array(ids), tuple(model.body(b).name for b in ids)


def motion_arrays(
    plan: Plan, model: mujoco.MjModel, layout: RobotLayout, *, dt: float
) -> dict[str, np.ndarray]:
    """The npz arrays of ``plan`` (module docstring) in float64, resampled every ``dt`` [s];
    ``model`` is the G1 with the locked joints of the dataset's ``layout``."""
    sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f) for f in TRACKED_FRAMES]
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
    ref = build_reference(
        plan,
        model,
        dt=dt,
        root=root,
        ee_sites=np.array(sites),
        lookahead_steps=(0,),
        weight=1.0,
        end_effectors=tuple(layout.end_effectors),
    )
    bodies, names = mjlab_bodies(model)
    k = ref.qpos.shape[0]
    held = np.searchsorted(plan.t, np.arange(k) * dt - _KNOT_TIME_TOL, side="left")
    v = plan.v[np.minimum(held, plan.n_knots - 1)]  # (K, nv) Pinocchio order, base frame
    qvel = v.copy()  # (K, nv) MuJoCo order: base linear velocity in the world frame
    qvel[:, 0:3] = np.einsum("kij,kj->ki", ref.rot, v[:, 0:3])
    cols = [g1.JOINT_NAMES.index(j) for j in layout.joint_names]
    joint_pos = np.zeros((k, len(g1.JOINT_NAMES)))
    joint_vel = np.zeros((k, len(g1.JOINT_NAMES)))
    joint_pos[:, cols] = ref.qpos[:, 7:]
    joint_vel[:, cols] = qvel[:, 6:]

    data = mujoco.MjData(model)
    pos, quat = np.empty((k, len(bodies), 3)), np.empty((k, len(bodies), 4))
    lin, ang = np.empty((k, len(bodies), 3)), np.empty((k, len(bodies), 3))
    for i in range(k):
        data.qpos[:], data.qvel[:] = ref.qpos[i], qvel[i]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        pos[i], quat[i] = data.xpos[bodies], data.xquat[bodies]
        cvel = data.cvel[bodies]  # (B, 6) angular then linear, at the root subtree's CoM
        offset = data.subtree_com[model.body_rootid[bodies]] - pos[i]
        ang[i] = cvel[:, 0:3]
        lin[i] = cvel[:, 3:6] - np.cross(cvel[:, 0:3], offset)
    return {
        "fps": np.array([1.0 / dt]),
        "joint_pos": joint_pos,
        "joint_vel": joint_vel,
        "body_pos_w": pos,
        "body_quat_w": quat,
        "body_lin_vel_w": lin,
        "body_ang_vel_w": ang,
        "joint_names": np.array(g1.JOINT_NAMES),
        "body_names": np.array(names),
    }


def check_kinematics(plan: Plan, model: mujoco.MjModel, *, tol: float = COM_TOLERANCE) -> None:
    """Raise `DatasetError` unless ``model``'s centre of mass at the plan's knots is the
    plan's ``com`` to ``tol`` [m]: the plans were made with this G1's kinematics and masses.

    This holds the body fields to the planner's robot without comparing robot-model hashes,
    which also cover what forward kinematics does not use (collision primitives, gains).
    """
    data = mujoco.MjData(model)
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
    err = 0.0
    for q, com in zip(plan.q, plan.com, strict=True):
        data.qpos[:] = pin_to_mj_qpos(q)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        err = max(err, float(np.max(np.abs(data.subtree_com[root] - com))))
    if err > tol:
        raise DatasetError(
            f"plan {plan.job_id}: its centre of mass differs by {err:.2e} m from this cwbp's G1 "
            f"at the same configurations (tolerance {tol:g} m): planned for another robot model"
        )


def motion_file(plan: Plan) -> str:
    """File name of ``plan``'s motion: ``TESTBED_SEQUENCE_JOBID.npz`` (ASCII, no separators)."""
    stem = f"{plan.testbed}_{plan.sequence}_{plan.job_id}"
    return re.sub(r"[^A-Za-z0-9_.-]", "-", stem) + ".npz"


def check_out(out: Path) -> None:
    """Any new folder can hold an mjlab export: nothing to check."""


def write(selection: Selection, tmp: Path, out: Path, bar: tqdm) -> None:
    """Write one npz per plan of ``selection`` (to be renamed to ``out``; ``bar`` counts
    the plans written) and
    ``index.json`` (source, fps, names and one entry per motion) into the folder ``tmp``."""
    from cwbp_planner.export import locked_joints

    meta = selection.meta
    model = build_mujoco_model(locked_joints(meta), floor=False)
    dt = SimConfig().control_dt
    motions = []
    for plan in selection.plans():
        check_kinematics(plan, model)
        arrays = motion_arrays(plan, model, meta.layout, dt=dt)
        for key in MOTION_KEYS:
            arrays[key] = arrays[key].astype(np.float32)
        name = motion_file(plan)
        np.savez(tmp / name, **arrays)
        f = plan.feasibility
        motions.append(
            {
                "file": name,
                "job_id": plan.job_id,
                "testbed": plan.testbed,
                "sequence": plan.sequence,
                "knee_style": plan.knee_style,
                "plan_kind": plan.plan_kind,
                "feasible": f.feasible,
                "infeasible_reason": f.reason,
                "duration": plan.duration,
                "n_frames": int(arrays["joint_pos"].shape[0]),
            }
        )
        bar.update(1)
    index = {
        "format": "mjlab-motion-npz",
        "source": {
            "name": meta.name,
            "path": str(selection.source.path),
            "sha256": selection.source.sha256,
            "robot_model_hash": meta.robot_model_hash,
        },
        "feasible_only": selection.feasible_only,
        "fps": 1.0 / dt,
        "joint_names": list(g1.JOINT_NAMES),
        "locked_joints": list(locked_joints(meta)),
        "body_names": list(mjlab_bodies(model)[1]),
        "motions": motions,
    }
    (tmp / "index.json").write_text(json.dumps(index, indent=2) + "\n")
