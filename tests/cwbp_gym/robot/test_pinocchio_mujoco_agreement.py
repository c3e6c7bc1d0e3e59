"""Pinocchio and MuJoCo hold the G1 to the same kinematics, masses and limits."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cwbp_gym.robot import g1
from cwbp_gym.robot.mujoco_model import build_mujoco_model
from cwbp_gym.robot.state import (
    mj_to_pin_qpos,
    mj_to_pin_qvel,
    pin_to_mj_qpos,
    pin_to_mj_qvel,
    quat_wxyz_to_matrix,
)

pin = pytest.importorskip("pinocchio")
from cwbp_gym.robot.pinocchio_model import build_pinocchio_model  # noqa: E402


@pytest.fixture(scope="module")
def models():
    return build_pinocchio_model(), build_mujoco_model()


def _random_configs(pm, n: int, seed: int = 0) -> list[np.ndarray]:
    """Random in-limit Pinocchio configurations with random base poses."""
    rng = np.random.default_rng(seed)
    lo, hi = pm.lowerPositionLimit[7:], pm.upperPositionLimit[7:]
    out = []
    for _ in range(n):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        out.append(np.concatenate([rng.uniform(-1, 1, 3), quat, rng.uniform(lo, hi)]))
    return out


def test_dimensions_and_joint_order(models):
    pm, mm = models
    assert (pm.nq, pm.nv, mm.nq, mm.nv, mm.nu) == (34, 33, 34, 33, 27)
    pin_joints = [pm.names[i] for i in range(2, pm.njoints)]
    mj_joints = [mm.joint(i).name for i in range(1, mm.njnt)]
    assert pin_joints == mj_joints == list(g1.actuated_joints())
    assert [mm.actuator(i).trnid[0] for i in range(mm.nu)] == list(range(1, mm.njnt))


def test_limits_agree_with_urdf(models):
    pm, mm = models
    specs = g1.joint_specs()
    for i, name in enumerate(g1.actuated_joints()):
        js = specs[name]
        np.testing.assert_allclose(mm.jnt_range[i + 1], [js.lower, js.upper])
        np.testing.assert_allclose(pm.lowerPositionLimit[7 + i], js.lower)
        np.testing.assert_allclose(pm.upperPositionLimit[7 + i], js.upper)
        np.testing.assert_allclose(pm.effortLimit[6 + i], js.effort)
        np.testing.assert_allclose(mm.actuator_forcerange[i], [-js.effort, js.effort])
        np.testing.assert_allclose(mm.dof_armature[6 + i], pm.armature[6 + i])
        np.testing.assert_allclose(mm.actuator_gainprm[i, 0], js.gains("tracking")[0])


def test_total_mass():
    full = build_pinocchio_model(locked=())
    assert sum(inertia.mass for inertia in full.inertias) == pytest.approx(
        g1.TOTAL_MASS_29DOF, rel=1e-9
    )
    mm = build_mujoco_model(locked=())
    assert mm.body_subtreemass[0] == pytest.approx(g1.TOTAL_MASS_29DOF, rel=1e-9)


def test_fk_com_and_mass_matrix_agree(models):
    pm, mm = models
    pd, md = pm.createData(), mujoco.MjData(mm)
    bodies = [mm.body(i).name for i in range(1, mm.nbody)]
    worst_p = worst_r = worst_m = 0.0
    for q in _random_configs(pm, 100):
        pin.forwardKinematics(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        com = pin.centerOfMass(pm, pd, q)
        M = pin.crba(pm, pd, q)
        M = np.triu(M) + np.triu(M, 1).T
        md.qpos[:] = pin_to_mj_qpos(q)
        mujoco.mj_forward(mm, md)
        for name in bodies:
            f = pd.oMf[pm.getFrameId(name)]
            worst_p = max(worst_p, np.abs(f.translation - md.body(name).xpos).max())
            worst_r = max(worst_r, np.abs(f.rotation - md.body(name).xmat.reshape(3, 3)).max())
        for name in g1.PLANNING_FRAMES:
            f = pd.oMf[pm.getFrameId(name)]
            worst_p = max(worst_p, np.abs(f.translation - md.site(name).xpos).max())
            worst_r = max(worst_r, np.abs(f.rotation - md.site(name).xmat.reshape(3, 3)).max())
        np.testing.assert_allclose(com, md.subtree_com[0], atol=1e-9)
        # MuJoCo's free-joint linear velocity is world-aligned: v_pin = T v_mj.
        T = np.eye(pm.nv)
        T[:3, :3] = quat_wxyz_to_matrix(md.qpos[3:7]).T
        M_mj = np.zeros((mm.nv, mm.nv))
        mujoco.mj_fullM(mm, md, M_mj)
        worst_m = max(worst_m, np.abs(T.T @ M @ T - M_mj).max() / np.abs(M_mj).max())
    assert worst_p < 1e-6, f"largest FK position disagreement {worst_p:.2e} m"
    assert worst_r < 1e-6, f"largest FK rotation disagreement {worst_r:.2e}"
    assert worst_m < 1e-6, f"largest relative mass-matrix disagreement {worst_m:.2e}"


def test_state_conversions_round_trip(models):
    pm, _ = models
    rng = np.random.default_rng(1)
    for q in _random_configs(pm, 5):
        v = rng.normal(size=pm.nv)
        np.testing.assert_allclose(mj_to_pin_qpos(pin_to_mj_qpos(q)), q)
        qvel = pin_to_mj_qvel(q, v)
        np.testing.assert_allclose(mj_to_pin_qvel(pin_to_mj_qpos(q), qvel), v, atol=1e-12)
        # World linear velocity of the base agrees with Pinocchio's frame velocity.
        pd = pm.createData()
        pin.forwardKinematics(pm, pd, q, v)
        world = pin.getVelocity(pm, pd, 1, pin.LOCAL_WORLD_ALIGNED).linear
        np.testing.assert_allclose(qvel[:3], world, atol=1e-12)


def test_locked_model_has_27_actuated_dofs():
    assert len(g1.actuated_joints()) == 27
    full = build_mujoco_model(locked=())
    assert full.nu == 29
    with pytest.raises(g1.RobotModelError, match="unknown joints"):
        g1.actuated_joints(("waist_wobble_joint",))


def test_collision_boxes_and_spheres_agree(models):
    """The refined set's boxes (the hands' are turned on their link) and spheres sit at the
    same world pose in Pinocchio's geometry model and in MuJoCo's collision geoms."""
    from cwbp_gym.robot.collision_model import REFINED_SET, Capsule
    from cwbp_gym.robot.pinocchio_model import build_collision_model

    pm, mm = models
    gm = build_collision_model(pm)
    pd, gd, md = pm.createData(), gm.createData(), mujoco.MjData(mm)
    for q in _random_configs(pm, 5, seed=1):
        pin.updateGeometryPlacements(pm, pd, gm, gd, q)
        md.qpos[:] = pin_to_mj_qpos(q)
        mujoco.mj_forward(mm, md)
        for prim in REFINED_SET.primitives:
            if isinstance(prim, Capsule):  # MuJoCo's capsule frame differs by a turn about z
                continue
            oMg = gd.oMg[gm.getGeometryId(prim.name)]
            geom = md.geom(f"col_{prim.name}")
            np.testing.assert_allclose(oMg.translation, geom.xpos, atol=1e-9)
            np.testing.assert_allclose(oMg.rotation, geom.xmat.reshape(3, 3), atol=1e-9)
