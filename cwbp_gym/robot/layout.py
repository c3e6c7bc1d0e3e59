"""The G1's dataset layout: the one `RobotLayout` the planner writes and the envs read."""

from __future__ import annotations

from cwbp_gym.dataset.meta import RobotLayout
from cwbp_gym.robot import g1
from cwbp_gym.robot.g1 import END_EFFECTORS

__all__ = ["END_EFFECTORS", "dataset_layout"]


def dataset_layout(locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS) -> RobotLayout:
    """The G1's dataset layout (nq = 34, nv = 33, nu = 27 with the default locked joints)."""
    joints, specs = g1.actuated_joints(locked), g1.joint_specs()
    return RobotLayout(
        nq=7 + len(joints),
        nv=6 + len(joints),
        nu=len(joints),
        joint_names=joints,
        end_effectors=END_EFFECTORS,
        contact_dims=tuple(6 if e in g1.FOOT_FRAMES else 3 for e in END_EFFECTORS),
        planning_frames=g1.PLANNING_FRAME_NAMES,
        joint_position_limits=tuple((specs[j].lower, specs[j].upper) for j in joints),
        torque_limits=tuple(specs[j].effort for j in joints),
    )
