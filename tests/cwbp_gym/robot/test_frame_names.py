"""Frame and end-effector names: `cwbp_gym.robot.g1` is their one source, and every user
(dataset layout, env, registry) lays its arrays out by them."""

from __future__ import annotations

from cwbp_gym.dataset.synthetic import synthetic_layout
from cwbp_gym.envs.reference import TRACKED_FRAMES
from cwbp_gym.registry.types import FRAME_GROUPS
from cwbp_gym.robot import g1
from cwbp_gym.robot.layout import dataset_layout


def test_groups_partition_the_planning_frames() -> None:
    groups = ((g1.TORSO_FRAME,), g1.PALM_FRAMES, g1.KNEE_FRAMES, g1.FOOT_FRAMES)
    assert g1.PLANNING_FRAME_NAMES == tuple(name for group in groups for name in group)
    assert g1.PLANNING_FRAME_NAMES == tuple(g1.PLANNING_FRAMES)
    assert g1.END_EFFECTORS == (*g1.FOOT_FRAMES, *g1.PALM_FRAMES)


def test_layouts_env_and_registry_use_the_robot_names() -> None:
    for layout in (dataset_layout(), synthetic_layout()):
        assert layout.end_effectors == g1.END_EFFECTORS
        assert layout.planning_frames == g1.PLANNING_FRAME_NAMES
        assert layout.contact_dims == (6, 6, 3, 3)
    assert TRACKED_FRAMES == g1.PLANNING_FRAME_NAMES[1:]  # all but the torso
    assert sum(FRAME_GROUPS.values(), ()) == g1.PLANNING_FRAME_NAMES
