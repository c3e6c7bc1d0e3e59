"""The Unitree G1: facts (`g1`), primitive collision sets, MuJoCo and Pinocchio builders.

`cwbp_gym.robot.g1` is the only place robot constants live, frame and end-effector names
included (`PLANNING_FRAME_NAMES`, `END_EFFECTORS`, ...); the Pinocchio builder needs the
``planner`` extra and is imported lazily.
"""

from __future__ import annotations

from cwbp_gym.robot.collision_model import PROXY_SET, REFINED_SET, CollisionSet
from cwbp_gym.robot.g1 import (
    DEFAULT_LOCKED_JOINTS,
    END_EFFECTORS,
    FOOT_FRAMES,
    JOINT_NAMES,
    KNEE_FRAMES,
    PALM_FRAMES,
    PLANNING_FRAME_NAMES,
    PLANNING_FRAMES,
    TORSO_FRAME,
    actuated_joints,
    joint_specs,
    model_hash,
    standing_joint_positions,
    urdf_path,
)
from cwbp_gym.robot.mujoco_model import build_mujoco_model, build_mujoco_spec, standing_qpos

__all__ = [
    "DEFAULT_LOCKED_JOINTS",
    "END_EFFECTORS",
    "FOOT_FRAMES",
    "JOINT_NAMES",
    "KNEE_FRAMES",
    "PALM_FRAMES",
    "PLANNING_FRAMES",
    "PLANNING_FRAME_NAMES",
    "PROXY_SET",
    "REFINED_SET",
    "TORSO_FRAME",
    "CollisionSet",
    "actuated_joints",
    "build_mujoco_model",
    "build_mujoco_spec",
    "joint_specs",
    "model_hash",
    "standing_joint_positions",
    "standing_qpos",
    "urdf_path",
]
