"""The MuJoCo scenes compile, carry the testbed's geometry and friction, and the standing
G1 at the nominal start and at every spawn corner touches nothing but the floor."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cwbp_gym.registry import load_testbed
from cwbp_gym.robot.mujoco_model import ENV_CONAFFINITY, ENV_CONTYPE, ENV_PRIORITY
from cwbp_gym.scenes import (
    ENV_PREFIX,
    TESTBED_CAMERA,
    build_scene_model,
    env_geom_ids,
    nominal_qpos,
    robot_collision_geom_ids,
)

TESTBEDS = ["Hole", "ObstructedHole", "TiltedStairs"]
CLEARANCE = 0.02  # [m] the standing robot keeps this far from every obstacle at spawn


@pytest.fixture(scope="module", params=TESTBEDS)
def scene(request):
    tb = load_testbed(request.param)
    return tb, build_scene_model(tb)


def test_scene_holds_every_obstacle_with_its_bits_and_friction(scene):
    tb, model = scene
    ids = env_geom_ids(model)
    assert sorted(model.geom(i).name for i in ids) == sorted(
        ENV_PREFIX + o.name for o in tb.obstacles
    )
    for gid in ids:
        obs = tb.obstacle(model.geom(gid).name.removeprefix(ENV_PREFIX))
        assert (model.geom_contype[gid], model.geom_conaffinity[gid]) == (
            ENV_CONTYPE,
            ENV_CONAFFINITY,
        )
        assert model.geom_priority[gid] == ENV_PRIORITY
        assert model.geom_friction[gid, 0] == pytest.approx(obs.friction)
        for s in tb.surfaces.values():
            if s.obstacle == obs.name:
                assert model.geom_friction[gid, 0] == pytest.approx(s.friction)
    floor = model.geom("floor").id
    assert model.geom_friction[floor, 0] == pytest.approx(tb.floor_friction)
    assert model.camera(TESTBED_CAMERA).id >= 0 and model.camera("track").id >= 0
    assert model.nlight >= 3


def test_scene_geometry_equals_the_registry(scene):
    """Every compiled obstacle's corners are the registry's (boxes and prism meshes)."""
    tb, model = scene
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for gid in env_geom_ids(model):
        obs = tb.obstacle(model.geom(gid).name.removeprefix(ENV_PREFIX))
        rot = data.geom_xmat[gid].reshape(3, 3)
        if model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_MESH:
            mid = model.geom_dataid[gid]
            start, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
            local = model.mesh_vert[start : start + n]
        else:
            half = model.geom_size[gid]
            local = (
                np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                * half
            )
        corners = data.geom_xpos[gid] + local @ rot.T
        gap = np.linalg.norm(corners[:, None] - obs.vertices[None], axis=2)
        assert gap.min(axis=1).max() < 1e-6 and gap.min(axis=0).max() < 1e-6, obs.name


def test_joint_limit_overrides_reach_the_model():
    model = build_scene_model("TiltedStairs")
    for side in ("left", "right"):
        assert model.jnt_range[model.joint(f"{side}_ankle_roll_joint").id] == pytest.approx(
            [-np.radians(36), np.radians(36)]
        )
    hole = build_scene_model("Hole")
    assert hole.jnt_range[hole.joint("left_ankle_roll_joint").id][1] == pytest.approx(0.2618)


def _clearance(model, data) -> tuple[float, str]:
    """Smallest signed distance [m] between a robot collision geom and an obstacle."""
    best, where = np.inf, ""
    fromto = np.zeros(6)
    for r in robot_collision_geom_ids(model):
        for e in env_geom_ids(model):
            d = mujoco.mj_geomDistance(model, data, int(r), int(e), 1.0, fromto)
            if d < best:
                best, where = d, f"{model.geom(r).name} - {model.geom(e).name}"
    return best, where


def test_standing_robot_is_collision_free_at_start_and_spawn_corners(scene):
    tb, model = scene
    data = mujoco.MjData(model)
    for xy in [tb.start.base_xy, *tb.spawn.corners()]:
        data.qpos[:] = nominal_qpos(model, tb, base_xy=xy)
        mujoco.mj_forward(model, data)
        for c in data.contact[: data.ncon]:  # only the soles touch, only the floor
            names = {model.geom(c.geom1).name, model.geom(c.geom2).name}
            assert "floor" in names and names & {"col_left_foot", "col_right_foot"}, names
            assert c.dist > -1e-4
        d, where = _clearance(model, data)
        assert d > CLEARANCE, (tb.name, xy, where, d)


def test_nominal_qpos_stands_on_the_ground(scene):
    tb, model = scene
    data = mujoco.MjData(model)
    data.qpos[:] = nominal_qpos(model, tb)
    mujoco.mj_kinematics(model, data)
    for foot in ("left_foot", "right_foot"):
        assert data.site(foot).xpos[2] == pytest.approx(tb.start.ground_z, abs=1e-9)
    assert data.qpos[:2] == pytest.approx(tb.start.base_xy)
