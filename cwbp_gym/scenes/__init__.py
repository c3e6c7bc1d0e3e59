"""MuJoCo scenes of the testbeds (robot + obstacles + lights + cameras) and their pictures."""

from __future__ import annotations

from cwbp_gym.scenes.builder import (
    ENV_PREFIX,
    TESTBED_CAMERA,
    build_scene_model,
    build_scene_spec,
    env_geom_ids,
    nominal_qpos,
    robot_collision_geom_ids,
)
from cwbp_gym.scenes.render import render_testbed

__all__ = [
    "ENV_PREFIX",
    "TESTBED_CAMERA",
    "build_scene_model",
    "build_scene_spec",
    "env_geom_ids",
    "nominal_qpos",
    "render_testbed",
    "robot_collision_geom_ids",
]
