"""The shipped plans' palm contacts are contacts a MuJoCo hand can make: at every knot of
every feasible plan of the default dataset where a palm is planned on a surface, the
env's own hand geoms reach at most 1 cm into any obstacle (the planner's hand box is the
env's collision geom, so a plan and its env agree where a hand can be)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cwbp_gym.dataset import load_dataset
from cwbp_gym.envs.registration import DEFAULT_DATASET
from cwbp_gym.robot import g1
from cwbp_gym.robot.state import pin_to_mj_qpos
from cwbp_gym.scenes.builder import build_scene_model, env_geom_ids

HAND_GEOMS = ("col_left_hand", "col_right_hand")
DEPTH_TOL = 0.01  # [m]


def test_planned_palm_contacts_keep_the_mujoco_hands_out_of_the_obstacles():
    plans = load_dataset(DEFAULT_DATASET).plans
    palms = [g1.END_EFFECTORS.index(p) for p in g1.PALM_FRAMES]
    checked, worst = 0, 0.0
    for plan in plans:
        model = build_scene_model(plan.testbed)
        data = mujoco.MjData(model)
        hands = [model.geom(n).id for n in HAND_GEOMS]
        obstacles = env_geom_ids(model)
        fromto = np.zeros(6)
        held = plan.active_contacts[plan.phase_index][:, palms].any(axis=1)
        for k in np.flatnonzero(held):
            data.qpos[:] = pin_to_mj_qpos(plan.q[k])
            mujoco.mj_kinematics(model, data)
            for h in hands:
                for o in obstacles:
                    d = mujoco.mj_geomDistance(model, data, h, o, 0.05, fromto)
                    worst = max(worst, -d)
            checked += 1
    if not checked:
        pytest.skip(f"{DEFAULT_DATASET}: no feasible plan holds a palm")
    assert worst <= DEPTH_TOL, f"a MuJoCo hand geom {worst * 100:.1f} cm inside an obstacle"
