"""The G1's dataset layout: the one `RobotLayout` the planner writes and the envs read."""

from __future__ import annotations

from cwbp_gym.dataset.meta import RobotLayout
from cwbp_gym.robot import g1

#: Contact end effectors, the column order of every contact array (feet 6D, palms 3D).
END_EFFECTORS: tuple[str, ...] = ("left_foot", "right_foot", "left_palm", "right_palm")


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
        planning_frames=tuple(g1.PLANNING_FRAMES),
        joint_position_limits=tuple((specs[j].lower, specs[j].upper) for j in joints),
        torque_limits=tuple(specs[j].effort for j in joints),
    )
