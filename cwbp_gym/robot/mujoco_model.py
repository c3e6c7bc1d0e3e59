"""The G1 as a MuJoCo model, built with `mujoco.MjSpec` from the same URDF as Pinocchio.

* meshes from the wheel are visuals only (group 2, no contacts); the URDF's collision
  meshes are dropped;
* a free joint ``floating_base`` on the pelvis; the locked joints are removed (their
  child bodies welded at 0 rad, exactly like Pinocchio's reduced model);
* one position actuator per actuated joint, ``kp``/``kd`` and armature from
  `cwbp_gym.robot.g1`, force limited to the URDF effort;
* collision geometry: `REFINED_SET` primitives (group 3). Contacts are robot–environment
  only (collision bits below); environment geoms take ``priority=1`` so that their
  friction decides every contact;
* a site per planning frame, a tracking camera on the pelvis.
"""

from __future__ import annotations

import mujoco
import numpy as np

from cwbp_gym.robot import g1
from cwbp_gym.robot.collision_model import REFINED_SET, Box, Capsule, Primitive, Sphere

#: Collision bits: robot geoms collide with environment geoms only.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
ENV_CONTYPE, ENV_CONAFFINITY = 1, 2
ENV_PRIORITY = 1

VISUAL_GROUP, COLLISION_GROUP = 2, 3
DEFAULT_TIMESTEP = 0.005  # [s], 200 Hz physics

_COMPILER_BLOCK = (
    '<mujoco><compiler discardvisual="false" fusestatic="false" strippath="false"/></mujoco>'
)


def _quat(rotation) -> list[float]:
    """MuJoCo quaternion (w, x, y, z) of a rotation matrix (rows)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(rotation, float).ravel())
    return quat.tolist()


def add_primitive_geom(body: mujoco.MjsBody, p: Primitive, *, rgba: tuple = (0.9, 0.4, 0.1, 0.35)):
    """Add primitive ``p`` (pose in ``body``'s frame) as a robot collision geom."""
    geom = body.add_geom(name=f"col_{p.name}", group=COLLISION_GROUP, rgba=list(rgba))
    if isinstance(p, Sphere):
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.size = [p.radius, 0.0, 0.0]
        geom.pos = list(p.centre)
    elif isinstance(p, Capsule):
        geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        geom.size = [p.radius, 0.0, 0.0]
        geom.fromto = [*p.a, *p.b]
    elif isinstance(p, Box):
        geom.type = mujoco.mjtGeom.mjGEOM_BOX
        geom.size = list(p.half)
        geom.pos = list(p.centre)
        geom.quat = _quat(p.rotation)
    geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
    geom.condim = 3
    geom.density = 0.0
    return geom


def add_floor(spec: mujoco.MjSpec, *, friction: float = 0.8) -> None:
    """A ground plane at z = 0 that collides with the robot."""
    floor = spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 0.05],
        rgba=[0.55, 0.6, 0.65, 1.0],
    )
    floor.contype, floor.conaffinity, floor.priority = ENV_CONTYPE, ENV_CONAFFINITY, ENV_PRIORITY
    floor.friction = [friction, 0.005, 0.0001]


def build_mujoco_spec(
    locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS,
    *,
    floor: bool = True,
    timestep: float = DEFAULT_TIMESTEP,
    gains: str = "tracking",
) -> mujoco.MjSpec:
    """The G1 (with ``locked`` joints removed) as an editable `mujoco.MjSpec`.

    ``gains`` names a PD profile of `cwbp_gym.robot.g1.GAIN_PROFILES`. Scenes (testbeds)
    add their geometry to the returned spec before compiling.
    """
    actuated = g1.actuated_joints(locked)
    text = g1.urdf_text().replace(
        '<robot name="g1_29dof_rev_1_0">', '<robot name="g1">' + _COMPILER_BLOCK, 1
    )
    spec = mujoco.MjSpec.from_string(text)
    spec.modelname = "g1"

    for geom in list(spec.geoms):
        if geom.contype != 0 or geom.conaffinity != 0:
            spec.delete(geom)  # the URDF's collision meshes
        else:
            geom.group = VISUAL_GROUP
            geom.density = 0.0
    for name in locked:
        spec.delete(spec.joint(name))
    spec.body(g1.ROOT_BODY).add_freejoint(name="floating_base")

    specs = g1.joint_specs()
    for name in actuated:
        js = specs[name]
        joint = spec.joint(name)
        joint.armature = js.armature
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.range = [js.lower, js.upper]
        act = spec.add_actuator(
            name=name.removesuffix("_joint"), target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        kp, kd = js.gains(gains)
        act.set_to_position(kp=kp, kv=kd)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-js.effort, js.effort]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE

    for prim in REFINED_SET.primitives:
        add_primitive_geom(spec.body(prim.parent), prim)
    for frame in g1.PLANNING_FRAMES.values():
        spec.body(frame.link).add_site(
            name=frame.name,
            pos=list(frame.offset),
            quat=_quat(frame.rotation),
            size=[0.015, 0, 0],
            rgba=[0.1, 0.8, 0.2, 1],
            group=4,
        )

    spec.body(g1.ROOT_BODY).add_camera(
        name="track",
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        pos=[2.2, -2.2, 0.6],
        xyaxes=[1, 1, 0, -0.3, 0.3, 1.2],
    )
    spec.worldbody.add_light(name="key", pos=[0, 0, 4], dir=[0, 0, -1], castshadow=False)
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 960

    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    if floor:
        add_floor(spec)
    return spec


def build_mujoco_model(
    locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS,
    *,
    floor: bool = True,
    gains: str = "tracking",
) -> mujoco.MjModel:
    """Compiled `mujoco.MjModel` of the G1 on flat ground (see `build_mujoco_spec`)."""
    return build_mujoco_spec(locked, floor=floor, gains=gains).compile()


def standing_qpos(
    model: mujoco.MjModel,
    locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS,
    *,
    base_xy: tuple[float, float] = (0.0, 0.0),
    ground_z: float = 0.0,
) -> np.ndarray:
    """MuJoCo ``qpos`` (nq,) of the standing posture with both soles on ``z = ground_z``."""
    data = mujoco.MjData(model)
    qpos = np.zeros(model.nq)
    qpos[3] = 1.0
    qpos[7:] = g1.standing_joint_positions(locked)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    sole_z = min(data.site(f).xpos[2] for f in g1.FOOT_FRAMES)
    qpos[:2] = base_xy
    qpos[2] = ground_z - sole_z
    return qpos
