"""Unitree G1 facts: the one place robot constants live.

Source of the kinematics, inertias and limits: the Unitree G1 29-DoF description
(``g1_29dof_rev_1_0.urdf``, BSD-3, Unitree's own) shipped in the ``example-robot-data``
wheel. Every other module (Pinocchio model, MuJoCo model, planner, env) reads it
through this module.

Actuation (joint-space PD, as run on the real robot by Unitree's low-level SDK):
the reflected rotor inertias (armatures) of the G1's four motor types are taken
from Unitree's public motor data as used by BeyondMimic (Liao et al. 2025,
``whole_body_tracking/robots/g1.py``) and mjlab (``asset_zoo/robots/unitree_g1/
g1_constants.py``):

====================  ==================  =====================================
motor                 armature [kg m^2]   joints
====================  ==================  =====================================
N7520-14.3 (14.3:1)   0.010177520         hip pitch, hip yaw, waist yaw
N7520-22.5 (22.5:1)   0.025101925         hip roll, knee
N5020-16   (16:1)     0.003609725         shoulders, elbow, wrist roll
2 x N5020 (linkage)   0.007219450         ankle pitch/roll, waist roll/pitch
W4010-25   (25:1)     0.00425             wrist pitch, wrist yaw
====================  ==================  =====================================

PD gains follow the same sources' rule: each joint is an over-damped second-order
system of natural frequency ω and damping ratio ζ = 2 about its reflected inertia,
``kp = I_a ω²`` [N m/rad], ``kd = 2 ζ I_a ω`` [N m s/rad]. Two profiles
(`GAIN_PROFILES`):

* ``"tracking"`` (ω = 2π·10 rad/s, BeyondMimic / mjlab): the environments' PD, under a
  policy that balances. Its ankle stiffness (2 × 28.5 N m/rad) is below the
  ``m g h_com ≈ 33.3·9.81·0.67 ≈ 219 N m/rad`` that a PD-only inverted pendulum needs:
  the robot falls without a policy (``tests/cwbp_gym/robot/test_standing.py``).
* ``"stand"`` (ω = 2π·30 rad/s, 9× stiffer): PD alone holds the standing posture.

Torque limits are the URDF ``effort`` limits [N m].
"""

from __future__ import annotations

import hashlib
import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from cwbp_gym.errors import RobotModelError
from cwbp_gym.robot.collision_model import IDENTITY, Matrix3, palm_pose

URDF_FILENAME = "g1_29dof_rev_1_0.urdf"
_DESCRIPTION_SUBDIR = Path("share/example-robot-data/robots/g1_description")
_URDF_MESH_PREFIX = "package://example-robot-data/robots/g1_description/meshes/"

#: The 29 revolute joints in URDF (= Pinocchio = MuJoCo) tree order.
JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)

#: The paper's 27-DoF model locks waist roll and waist pitch (at 0 rad).
DEFAULT_LOCKED_JOINTS: tuple[str, ...] = ("waist_roll_joint", "waist_pitch_joint")

ROOT_BODY = "pelvis"
TOTAL_MASS_29DOF = 33.34114202  # [kg], sum of the URDF link masses

#: PD natural frequency per gain profile [rad/s] (see the module docstring).
GAIN_PROFILES: dict[str, float] = {
    "tracking": 2.0 * math.pi * 10.0,
    "stand": 2.0 * math.pi * 30.0,
}
DAMPING_RATIO = 2.0

#: Reflected rotor inertia per motor type [kg m^2] (sources in the module docstring).
MOTOR_ARMATURE: dict[str, float] = {
    "N7520-14.3": 0.010177520,
    "N7520-22.5": 0.025101925,
    "N5020-16": 0.003609725,
    "2xN5020-16": 2.0 * 0.003609725,
    "W4010-25": 0.00425,
}

_MOTOR_OF_JOINT_SUFFIX: tuple[tuple[str, str], ...] = (
    ("hip_pitch_joint", "N7520-14.3"),
    ("hip_yaw_joint", "N7520-14.3"),
    ("waist_yaw_joint", "N7520-14.3"),
    ("hip_roll_joint", "N7520-22.5"),
    ("knee_joint", "N7520-22.5"),
    ("ankle_pitch_joint", "2xN5020-16"),
    ("ankle_roll_joint", "2xN5020-16"),
    ("waist_roll_joint", "2xN5020-16"),
    ("waist_pitch_joint", "2xN5020-16"),
    ("shoulder_pitch_joint", "N5020-16"),
    ("shoulder_roll_joint", "N5020-16"),
    ("shoulder_yaw_joint", "N5020-16"),
    ("elbow_joint", "N5020-16"),
    ("wrist_roll_joint", "N5020-16"),
    ("wrist_pitch_joint", "W4010-25"),
    ("wrist_yaw_joint", "W4010-25"),
)


@dataclass(frozen=True, kw_only=True)
class PlanningFrame:
    """A named frame rigidly attached to a link: ``offset`` [m] and ``rotation`` (rows of
    the matrix whose columns are the frame's axes) in the link frame."""

    name: str
    link: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation: Matrix3 = IDENTITY


_LEFT_PALM, _RIGHT_PALM = palm_pose("left"), palm_pose("right")

#: The planning frames of the paper (torso, palms, knees, feet), used everywhere.
#: Palms: the centre of the hand box's palm face, z its inward normal
#: (`collision_model.palm_pose`); feet: the sole centre under the ankle-roll link (foot
#: mesh spans x in [-0.066, 0.142], its sole at z = -0.0354).
PLANNING_FRAMES: dict[str, PlanningFrame] = {
    f.name: f
    for f in (
        PlanningFrame(name="torso", link="torso_link"),
        PlanningFrame(
            name="left_palm",
            link="left_rubber_hand",
            offset=_LEFT_PALM[0],
            rotation=_LEFT_PALM[1],
        ),
        PlanningFrame(
            name="right_palm",
            link="right_rubber_hand",
            offset=_RIGHT_PALM[0],
            rotation=_RIGHT_PALM[1],
        ),
        PlanningFrame(name="left_knee", link="left_knee_link"),
        PlanningFrame(name="right_knee", link="right_knee_link"),
        PlanningFrame(name="left_foot", link="left_ankle_roll_link", offset=(0.038, 0.0, -0.0354)),
        PlanningFrame(
            name="right_foot", link="right_ankle_roll_link", offset=(0.038, 0.0, -0.0354)
        ),
    )
}

#: Planning-frame names in the paper's order: torso, palms, knees, feet.
PLANNING_FRAME_NAMES: tuple[str, ...] = tuple(PLANNING_FRAMES)
#: The planning frames by body part, the pairs ordered (left, right).
TORSO_FRAME: str = "torso"
FOOT_FRAMES: tuple[str, ...] = ("left_foot", "right_foot")
PALM_FRAMES: tuple[str, ...] = ("left_palm", "right_palm")
KNEE_FRAMES: tuple[str, ...] = ("left_knee", "right_knee")
#: Contact end effectors, the column order of every contact array: feet carry 6D wrenches,
#: palms 3D forces.
END_EFFECTORS: tuple[str, ...] = (*FOOT_FRAMES, *PALM_FRAMES)

#: Nominal standing posture [rad]: knees slightly bent, arms slightly abducted
#: (unlisted joints are 0). Soles are flat and level in this posture.
STANDING_JOINT_POSITIONS: dict[str, float] = {
    "left_hip_pitch_joint": -0.20,
    "left_knee_joint": 0.42,
    "left_ankle_pitch_joint": -0.22,
    "right_hip_pitch_joint": -0.20,
    "right_knee_joint": 0.42,
    "right_ankle_pitch_joint": -0.22,
    "left_shoulder_pitch_joint": 0.20,
    "left_shoulder_roll_joint": 0.20,
    "left_elbow_joint": 0.60,
    "right_shoulder_pitch_joint": 0.20,
    "right_shoulder_roll_joint": -0.20,
    "right_elbow_joint": 0.60,
}


@dataclass(frozen=True, kw_only=True)
class JointSpec:
    """One revolute joint: limits from the URDF and actuation from the motor table."""

    name: str
    lower: float  # [rad]
    upper: float  # [rad]
    effort: float  # [N m]
    velocity: float  # [rad/s]
    motor: str
    armature: float  # [kg m^2]

    def gains(self, profile: str = "tracking") -> tuple[float, float]:
        """``(kp [N m/rad], kd [N m s/rad])`` of this joint under gain ``profile``."""
        try:
            omega = GAIN_PROFILES[profile]
        except KeyError:
            raise RobotModelError(
                f"unknown gain profile {profile!r}; valid: {sorted(GAIN_PROFILES)}"
            ) from None
        return self.armature * omega**2, 2.0 * DAMPING_RATIO * self.armature * omega


@cache
def description_dir() -> Path:
    """The ``g1_description`` folder installed by the ``example-robot-data`` wheel."""
    for entry in sys.path:
        for up in (Path(entry) / "../../..", Path(entry)):
            candidate = (up / _DESCRIPTION_SUBDIR).resolve()
            if (candidate / "urdf" / URDF_FILENAME).is_file():
                return candidate
    raise RobotModelError(
        f"G1 description ({_DESCRIPTION_SUBDIR}/urdf/{URDF_FILENAME}) not found on sys.path: "
        "install the `example-robot-data` wheel (a core dependency of cwbp)."
    )


def urdf_path() -> Path:
    """Path of the G1 29-DoF URDF file."""
    return description_dir() / "urdf" / URDF_FILENAME


def mesh_dir() -> Path:
    """Folder of the G1 STL meshes."""
    return description_dir() / "meshes"


@cache
def urdf_text() -> str:
    """The URDF with mesh URIs resolved to absolute paths (readable by Pinocchio and MuJoCo)."""
    return urdf_path().read_text().replace(_URDF_MESH_PREFIX, str(mesh_dir()) + "/")


def motor_of(joint: str) -> str:
    """The motor type driving ``joint`` (a key of `MOTOR_ARMATURE`)."""
    for suffix, motor in _MOTOR_OF_JOINT_SUFFIX:
        if joint.endswith(suffix):
            return motor
    raise RobotModelError(f"no motor known for joint {joint!r}")


@cache
def joint_specs() -> dict[str, JointSpec]:
    """All 29 joints (URDF order) with limits, motor, armature and gains."""
    root = ET.fromstring(urdf_text())
    specs: dict[str, JointSpec] = {}
    for j in root.iter("joint"):
        if j.get("type") != "revolute":
            continue
        lim = j.find("limit")
        if lim is None:
            raise RobotModelError(f"{urdf_path()}: joint {j.get('name')!r} has no <limit>")
        name = j.get("name", "")
        motor = motor_of(name)
        specs[name] = JointSpec(
            name=name,
            lower=float(lim.get("lower", "nan")),
            upper=float(lim.get("upper", "nan")),
            effort=float(lim.get("effort", "nan")),
            velocity=float(lim.get("velocity", "nan")),
            motor=motor,
            armature=MOTOR_ARMATURE[motor],
        )
    if tuple(specs) != JOINT_NAMES:
        raise RobotModelError(f"{urdf_path()}: joint order differs from cwbp_gym.robot.JOINT_NAMES")
    return specs


def actuated_joints(locked: tuple[str, ...] = DEFAULT_LOCKED_JOINTS) -> tuple[str, ...]:
    """Joint names left free after locking ``locked`` (27 by default), in tree order."""
    unknown = sorted(set(locked) - set(JOINT_NAMES))
    if unknown:
        raise RobotModelError(f"cannot lock unknown joints {unknown}; valid: {list(JOINT_NAMES)}")
    return tuple(j for j in JOINT_NAMES if j not in locked)


def standing_joint_positions(locked: tuple[str, ...] = DEFAULT_LOCKED_JOINTS) -> np.ndarray:
    """Standing posture of the actuated joints [rad], shape (nu,)."""
    return np.array([STANDING_JOINT_POSITIONS.get(j, 0.0) for j in actuated_joints(locked)])


def model_hash(locked: tuple[str, ...] = DEFAULT_LOCKED_JOINTS) -> str:
    """sha256 of everything that defines the robot model: URDF, locked joints, actuation,
    planning frames and collision primitives. Datasets record it; a mismatch means plans
    were made for another robot."""
    from cwbp_gym.robot import collision_model

    h = hashlib.sha256(urdf_path().read_bytes())
    h.update(repr(sorted(locked)).encode())
    h.update(repr(sorted(MOTOR_ARMATURE.items())).encode())
    h.update(repr((sorted(GAIN_PROFILES.items()), DAMPING_RATIO)).encode())
    h.update(repr(sorted(PLANNING_FRAMES.items())).encode())
    h.update(repr(collision_model.PROXY_SET).encode())
    h.update(repr(collision_model.REFINED_SET).encode())
    return h.hexdigest()
