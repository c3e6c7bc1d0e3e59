"""The G1 stands under joint PD on flat ground in MuJoCo (and why the tracking gains alone
cannot hold it)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cwbp_gym.robot import g1
from cwbp_gym.robot.mujoco_model import build_mujoco_model, standing_qpos


def _simulate_standing(gains: str, seconds: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Base heights (steps,), final qpos, and MuJoCo warning count of a PD stand."""
    model = build_mujoco_model(gains=gains)
    data = mujoco.MjData(model)
    data.qpos[:] = standing_qpos(model)
    data.ctrl[:] = g1.standing_joint_positions()
    heights = []
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        heights.append(data.qpos[2])
    return np.asarray(heights), data.qpos.copy(), sum(w.number for w in data.warning)


def test_standing_pd_holds_for_5_seconds():
    heights, qpos, warnings = _simulate_standing("stand", 5.0)
    z0 = standing_qpos(build_mujoco_model())[2]
    assert warnings == 0
    assert np.abs(heights - z0).max() < 0.02, "base height drift above 2 cm"
    # Upright: the base z axis stays within 5 degrees of vertical.
    x, y = qpos[4:6]
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    assert cos_tilt > np.cos(np.deg2rad(5.0))


def test_standing_pose_is_statically_balanced():
    """At the standing posture the CoM projects inside the feet's support rectangle."""
    model = build_mujoco_model()
    data = mujoco.MjData(model)
    data.qpos[:] = standing_qpos(model)
    mujoco.mj_forward(model, data)
    corners = []
    for foot in ("left_foot", "right_foot"):
        gid = model.geom(f"col_{foot}").id
        half = model.geom_size[gid]
        for sx in (-1, 1):
            for sy in (-1, 1):
                local = np.array([sx * half[0], sy * half[1], -half[2]])
                corners.append(data.geom_xpos[gid] + data.geom_xmat[gid].reshape(3, 3) @ local)
    corners = np.asarray(corners)
    com = data.subtree_com[0]
    assert corners[:, 0].min() < com[0] < corners[:, 0].max()
    assert corners[:, 1].min() < com[1] < corners[:, 1].max()
    np.testing.assert_allclose(corners[:, 2], 0.0, atol=1e-6)  # soles flat on the ground


def test_tracking_gains_ankle_stiffness_below_inverted_pendulum_bound():
    """Documents why the env needs a policy: 2 k_ankle < m g h_com for the tracking gains."""
    model = build_mujoco_model()
    data = mujoco.MjData(model)
    data.qpos[:] = standing_qpos(model)
    mujoco.mj_forward(model, data)
    ankle_z = data.body("left_ankle_roll_link").xpos[2]
    mgh = model.body_subtreemass[0] * 9.81 * (data.subtree_com[0][2] - ankle_z)
    k_track = g1.joint_specs()["left_ankle_pitch_joint"].gains("tracking")[0]
    k_stand = g1.joint_specs()["left_ankle_pitch_joint"].gains("stand")[0]
    assert 2 * k_track < mgh < 2 * k_stand
    with pytest.raises(g1.RobotModelError, match="unknown gain profile"):
        g1.joint_specs()["left_ankle_pitch_joint"].gains("wobbly")
