"""The Unitree G1: facts (`g1`), primitive collision sets, MuJoCo and Pinocchio builders.

`cwbp_gym.robot.g1` is the only place robot constants live; the Pinocchio builder needs
the ``planner`` extra and is imported lazily.
"""

from __future__ import annotations

from cwbp_gym.robot.collision_model import PROXY_SET, REFINED_SET, CollisionSet
from cwbp_gym.robot.g1 import (
    DEFAULT_LOCKED_JOINTS,
    FOOT_FRAMES,
    JOINT_NAMES,
    PALM_FRAMES,
    PLANNING_FRAMES,
    actuated_joints,
    joint_specs,
    model_hash,
    standing_joint_positions,
    urdf_path,
)
from cwbp_gym.robot.mujoco_model import build_mujoco_model, build_mujoco_spec, standing_qpos

__all__ = [
    "DEFAULT_LOCKED_JOINTS",
    "FOOT_FRAMES",
    "JOINT_NAMES",
    "PALM_FRAMES",
    "PLANNING_FRAMES",
    "PROXY_SET",
    "REFINED_SET",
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
