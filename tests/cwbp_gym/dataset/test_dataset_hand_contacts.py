"""The shipped plans' palm contacts are contacts a MuJoCo hand can make: at every knot of
every feasible plan of the default dataset where a palm is planned on a surface, the
env's own geom of that hand reaches at most 1 cm into any obstacle (the planner's hand
box is the env's collision geom, so a plan and its env agree where a hand can be); at
every knot, every hand geom stays within the check's penetration tolerance (a released
hand leaves its wall during the knot after its contact)."""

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
HAND_OF = dict(zip(g1.PALM_FRAMES, HAND_GEOMS, strict=True))
DEPTH_TOL = 0.01  # [m]
PENETRATION_TOL = 0.025  # [m], the check's (cwbp_planner.stage3.tolerances)


def test_planned_palm_contacts_keep_the_mujoco_hands_out_of_the_obstacles():
    plans = load_dataset(DEFAULT_DATASET).plans
    palms = [g1.END_EFFECTORS.index(p) for p in g1.PALM_FRAMES]
    checked, worst_held, worst_any = 0, 0.0, 0.0
    fromto = np.zeros(6)
    for plan in plans:
        model = build_scene_model(plan.testbed)
        data = mujoco.MjData(model)
        obstacles = env_geom_ids(model)
        held = plan.active_contacts[plan.phase_index][:, palms]  # (T, 2)
        for k in range(len(plan.t)):
            data.qpos[:] = pin_to_mj_qpos(plan.q[k])
            mujoco.mj_kinematics(model, data)
            for palm, on in zip(g1.PALM_FRAMES, held[k], strict=True):
                h = model.geom(HAND_OF[palm]).id
                depth = max(-mujoco.mj_geomDistance(model, data, h, o, 0.05, fromto)
                            for o in obstacles)  # fmt: skip
                worst_any = max(worst_any, depth)
                if on:
                    worst_held = max(worst_held, depth)
                    checked += 1
    if not checked:
        pytest.skip(f"{DEFAULT_DATASET}: no feasible plan holds a palm")
    assert worst_held <= DEPTH_TOL, f"a held hand's geom {worst_held * 100:.1f} cm inside"
    assert worst_any <= PENETRATION_TOL, f"a hand geom {worst_any * 100:.1f} cm inside"
