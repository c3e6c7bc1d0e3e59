"""MuJoCo scenes: the G1 (`cwbp_gym.robot.mujoco_model`) plus a testbed's obstacles.

* obstacles are static world geoms named ``env_<name>``: boxes as boxes, prisms as convex
  meshes; collision bits ``ENV_CONTYPE``/``ENV_CONAFFINITY`` and priority ``ENV_PRIORITY``
  so that each obstacle's friction (that of its contact surfaces) decides its contacts;
* the floor plane carries the floor surfaces' friction;
* the testbed's joint-limit overrides (e.g. the stairs' +-36 deg ankle roll) are applied;
* lights, a checker floor, the robot's pelvis-tracking camera ``track`` and a fixed camera
  ``testbed`` on the testbed's view.
"""

from __future__ import annotations

import mujoco
import numpy as np

from cwbp_gym.registry import Obstacle, Testbed, load_testbed
from cwbp_gym.robot import g1
from cwbp_gym.robot.mujoco_model import (
    DEFAULT_TIMESTEP,
    ENV_CONAFFINITY,
    ENV_CONTYPE,
    ENV_PRIORITY,
    add_floor,
    build_mujoco_spec,
    standing_qpos,
)

ENV_PREFIX = "env_"
TESTBED_CAMERA = "testbed"
_TORSIONAL, _ROLLING = 0.005, 0.0001  # as the robot module's floor


def _resolve(testbed: Testbed | str) -> Testbed:
    return load_testbed(testbed) if isinstance(testbed, str) else testbed


def _quat(rotation: np.ndarray) -> list[float]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=float).ravel())
    return quat.tolist()


def _add_obstacle(spec: mujoco.MjSpec, obs: Obstacle) -> None:
    name = ENV_PREFIX + obs.name
    geom = spec.worldbody.add_geom(name=name, pos=obs.pos.tolist(), quat=_quat(obs.rotation))
    if obs.kind == "box":
        geom.type = mujoco.mjtGeom.mjGEOM_BOX
        geom.size = (np.asarray(obs.size) / 2.0).tolist()
    else:
        spec.add_mesh(name=name, uservert=obs.local_vertices().ravel().tolist())
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = name
    geom.rgba = list(obs.rgba)
    geom.contype, geom.conaffinity, geom.priority = ENV_CONTYPE, ENV_CONAFFINITY, ENV_PRIORITY
    geom.friction = [obs.friction, _TORSIONAL, _ROLLING]
    geom.condim = 3
    geom.group = 0


def _add_dressing(spec: mujoco.MjSpec, testbed: Testbed) -> None:
    """Checker floor, lights and the fixed testbed camera."""
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.32, 0.36, 0.4],
        rgb2=[0.42, 0.46, 0.5],
        width=256,
        height=256,
    )
    mat = spec.add_material(name="grid", texrepeat=[8, 8], reflectance=0.0)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    floor = spec.geom("floor")
    floor.material = "grid"
    floor.size = [4.0, 4.0, 0.05]
    lo, hi = testbed.domain
    centre = ((lo + hi) / 2.0).tolist()
    spec.worldbody.add_light(
        name="sun", pos=[centre[0] - 1.5, centre[1] - 1.0, 4.0], dir=[0.35, 0.25, -1.0],
        castshadow=True, diffuse=[0.6, 0.6, 0.6],
    )  # fmt: skip
    spec.worldbody.add_light(
        name="fill", pos=[centre[0] + 2.0, centre[1] + 2.0, 3.0], dir=[-0.5, -0.5, -0.6],
        castshadow=False, diffuse=[0.3, 0.3, 0.3],
    )  # fmt: skip
    view = testbed.view
    az, el = np.radians(view.azimuth), np.radians(view.elevation)
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    spec.worldbody.add_camera(
        name=TESTBED_CAMERA,
        pos=(np.asarray(view.lookat) - view.distance * forward).tolist(),
        xyaxes=[*right.tolist(), *up.tolist()],
        fovy=45.0,
    )


def build_scene_spec(
    testbed: Testbed | str,
    locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS,
    *,
    timestep: float = DEFAULT_TIMESTEP,
) -> mujoco.MjSpec:
    """Editable `mujoco.MjSpec` of the G1 (``locked`` joints removed) in ``testbed``."""
    tb = _resolve(testbed)
    spec = build_mujoco_spec(locked, floor=False, timestep=timestep)
    spec.modelname = f"g1_{tb.name}"
    add_floor(spec, friction=tb.floor_friction)
    actuated = set(g1.actuated_joints(locked))
    for joint, (lo, hi) in tb.joint_limits.items():
        if joint in actuated:
            spec.joint(joint).range = [lo, hi]
    for obs in tb.obstacles:
        _add_obstacle(spec, obs)
    _add_dressing(spec, tb)
    return spec


def build_scene_model(
    testbed: Testbed | str,
    locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS,
    *,
    timestep: float = DEFAULT_TIMESTEP,
) -> mujoco.MjModel:
    """Compiled `mujoco.MjModel` of `build_scene_spec`."""
    return build_scene_spec(testbed, locked, timestep=timestep).compile()


def nominal_qpos(
    model: mujoco.MjModel,
    testbed: Testbed | str,
    locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS,
    *,
    base_xy: tuple[float, float] | None = None,
) -> np.ndarray:
    """``qpos`` (nq,) of the standing G1 at the testbed's nominal start (or at ``base_xy``
    [m]), heading ``start.yaw``, soles on ``start.ground_z``."""
    tb = _resolve(testbed)
    xy = tb.start.base_xy if base_xy is None else base_xy
    qpos = standing_qpos(model, locked, base_xy=(0.0, 0.0), ground_z=tb.start.ground_z)
    yaw = tb.start.yaw
    qpos[3:7] = [np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)]
    qpos[:2] = xy
    return qpos


def env_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the obstacle geoms (``env_*``; the floor excluded)."""
    names = [model.geom(i).name for i in range(model.ngeom)]
    return np.array([i for i, n in enumerate(names) if n.startswith(ENV_PREFIX)], dtype=int)


def robot_collision_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the robot's collision primitives (those that touch the environment)."""
    from cwbp_gym.robot.mujoco_model import ROBOT_CONTYPE

    return np.flatnonzero(model.geom_contype == ROBOT_CONTYPE)
