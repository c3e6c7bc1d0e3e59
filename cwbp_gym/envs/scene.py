"""The env's MuJoCo model: the testbed scene of `cwbp_gym.scenes` plus the sensors the MDP
terms read, and the ids and views those terms index with (Playground's "base" layer).

Contact sensors (MuJoCo ``contact``, ``reduce="netforce"``, computed inside `mj_step`):
one per contact end effector (``found``, net ``force`` [N] on the environment, force-weighted
``pos`` [m], world frame) and one each for the hips, the pelvis and the torso (``found``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from cwbp_gym.envs.reference import TRACKED_FRAMES
from cwbp_gym.registry import Testbed
from cwbp_gym.robot import g1
from cwbp_gym.scenes import build_scene_spec

__all__ = ["HIP_LINKS", "SceneIndex", "build_scene", "index_scene"]

HIP_LINKS: tuple[str, ...] = ("left_hip_roll_link", "right_hip_roll_link")
_CONTACT_BITS = 1 | 2 | 16  # sensor data: found, force, pos
_NETFORCE = 3  # mjtConDataReduce "netforce"
_PREFIX = "cwbp_contact_"


def _add_contact_sensor(spec: mujoco.MjSpec, name: str, body: str, bits: int) -> None:
    spec.add_sensor(
        name=_PREFIX + name,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        objname=body,
        intprm=[bits, _NETFORCE, 1],
    )


def _torso_link() -> str:
    return g1.PLANNING_FRAMES[g1.TORSO_FRAME].link


def build_scene(
    testbed: Testbed, *, timestep: float, locked: tuple[str, ...], gains: str
) -> mujoco.MjModel:
    """Compile the testbed scene of `cwbp_gym.scenes` with the env's sensors, the PD gains
    of profile ``gains`` on every actuator."""
    spec = build_scene_spec(testbed, locked, timestep=timestep)
    if gains != "tracking":  # the scene builder uses the robot's default ("tracking") gains
        specs = g1.joint_specs()
        for act in spec.actuators:
            kp, kd = specs[act.target].gains(gains)
            act.set_to_position(kp=kp, kv=kd)
    for ee in g1.END_EFFECTORS:
        _add_contact_sensor(spec, ee, g1.PLANNING_FRAMES[ee].link, _CONTACT_BITS)
    for link in (*HIP_LINKS, g1.ROOT_BODY, _torso_link()):
        _add_contact_sensor(spec, link, link, 1)
    return spec.compile()


@dataclass(frozen=True, eq=False)
class SceneIndex:
    """Ids into the compiled model (all NumPy, picklable)."""

    root: int  # the pelvis body (free joint)
    ee_sites: np.ndarray  # (6,) sites of TRACKED_FRAMES
    frame_sites: np.ndarray  # (7,) sites of every planning frame (obstacle distances)
    contact_adr: int  # sensordata start of the 4 x 7 end-effector block
    flag_adr: np.ndarray  # (3,) sensordata of the hip left/right and pelvis "found"
    torso_adr: int  # sensordata of the torso's "found" (the topple termination)
    effort: np.ndarray  # (nu,) [N m] actuator force limits
    act_dofs: np.ndarray  # (nu,) dof address of each actuator's joint (feed-forward torques)
    env_geoms: np.ndarray  # geoms of the environment (their friction decides contacts)
    mass_bodies: np.ndarray  # bodies scaled by the mass randomisation
    hand_bodies: np.ndarray  # (2,) bodies of the palms (hand pushes)
    hand_sites: np.ndarray  # (2,) palm sites (push application points)
    weight: float  # [N] nominal robot weight m g
    obstacle_A: np.ndarray  # (n_obstacles * F, 3) outward face normals, F rows per obstacle
    obstacle_b: np.ndarray  # (n_obstacles * F,) [m]
    n_faces: int  # F: faces per obstacle after padding


def _ids(model: mujoco.MjModel, kind: mujoco.mjtObj, names: tuple[str, ...]) -> np.ndarray:
    out = np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=np.int64)
    if np.any(out < 0):
        missing = [n for n, i in zip(names, out, strict=True) if i < 0]
        raise ValueError(f"model lacks {kind.name} {missing}")
    return out


def index_scene(model: mujoco.MjModel, testbed: Testbed, mass_links: tuple[str, ...]) -> SceneIndex:
    """Ids, sensor addresses and obstacle half-spaces for ``model`` of ``testbed``."""
    sens = _ids(
        model,
        mujoco.mjtObj.mjOBJ_SENSOR,
        tuple(_PREFIX + n for n in (*g1.END_EFFECTORS, *HIP_LINKS, g1.ROOT_BODY, _torso_link())),
    )
    adr = model.sensor_adr[sens]
    if np.any(np.diff(adr[:4]) != 7):
        raise ValueError("end-effector contact sensors are not contiguous")
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
    robot = model.body_rootid[model.geom_bodyid] == root
    colliding = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    palms = tuple(g1.PLANNING_FRAMES[p].link for p in g1.PALM_FRAMES)
    F = max((len(o.b) for o in testbed.obstacles), default=0)
    A, b = np.zeros((len(testbed.obstacles), F, 3)), np.full((len(testbed.obstacles), F), 1e9)
    for i, o in enumerate(testbed.obstacles):  # padding rows 0 x <= 1e9 are never active
        A[i, : len(o.b)], b[i, : len(o.b)] = o.A, o.b
    return SceneIndex(
        root=int(root),
        ee_sites=_ids(model, mujoco.mjtObj.mjOBJ_SITE, TRACKED_FRAMES),
        frame_sites=_ids(model, mujoco.mjtObj.mjOBJ_SITE, tuple(g1.PLANNING_FRAMES)),
        contact_adr=int(adr[0]),
        flag_adr=adr[4:7].astype(np.int64),
        torso_adr=int(adr[7]),
        effort=model.actuator_forcerange[:, 1].copy(),
        act_dofs=model.jnt_dofadr[model.actuator_trnid[:, 0]].astype(np.int64),
        env_geoms=np.flatnonzero(colliding & ~robot),
        mass_bodies=_ids(model, mujoco.mjtObj.mjOBJ_BODY, mass_links),
        hand_bodies=_ids(model, mujoco.mjtObj.mjOBJ_BODY, palms),
        hand_sites=_ids(model, mujoco.mjtObj.mjOBJ_SITE, g1.PALM_FRAMES),
        weight=float(model.body_subtreemass[root] * -model.opt.gravity[2]),
        obstacle_A=A.reshape(-1, 3),
        obstacle_b=b.reshape(-1),
        n_faces=F,
    )
