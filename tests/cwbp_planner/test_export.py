"""`cwbp-planner export`: mjlab motion npz and Minari datasets of the shipped dataset's plans
reproduce the plans (joint positions and base pose to 1e-6), their body fields are MuJoCo's
forward kinematics and their velocities the derivatives of their positions; malformed
requests fail clearly and write nothing."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from cwbp_gym.dataset import Dataset, load_dataset, resolve_dataset, write_dataset
from cwbp_gym.errors import DatasetError
from cwbp_gym.robot import g1
from cwbp_gym.robot.mujoco_model import build_mujoco_model
from cwbp_gym.robot.state import mj_to_pin_qpos, mj_to_pin_qvel
from cwbp_planner.cli import main
from cwbp_planner.export import ExportError, export_dataset
from cwbp_planner.export.to_mjlab import MOTION_KEYS, check_kinematics, motion_arrays

SHIPPED = "cwbp-g1-v2"  # 5 dynamic plans (4 feasible), knots every 40 ms
DT = 0.02  # [s] the envs' policy step: mjlab's frame period

#: mjlab's G1 bodies (`MotionLoader`'s body axis) and joints (its ``joint_pos`` columns), as
#: listed in mujocolab/mjlab ``src/mjlab/asset_zoo/robots/unitree_g1/xmls/g1.xml`` (and the
#: joint list of ``src/mjlab/scripts/csv_to_npz.py``).
MJLAB_G1_BODIES = (
    "pelvis",
    "left_hip_pitch_link",
    "left_hip_roll_link",
    "left_hip_yaw_link",
    "left_knee_link",
    "left_ankle_pitch_link",
    "left_ankle_roll_link",
    "right_hip_pitch_link",
    "right_hip_roll_link",
    "right_hip_yaw_link",
    "right_knee_link",
    "right_ankle_pitch_link",
    "right_ankle_roll_link",
    "waist_yaw_link",
    "waist_roll_link",
    "torso_link",
    "left_shoulder_pitch_link",
    "left_shoulder_roll_link",
    "left_shoulder_yaw_link",
    "left_elbow_link",
    "left_wrist_roll_link",
    "left_wrist_pitch_link",
    "left_wrist_yaw_link",
    "right_shoulder_pitch_link",
    "right_shoulder_roll_link",
    "right_shoulder_yaw_link",
    "right_elbow_link",
    "right_wrist_roll_link",
    "right_wrist_pitch_link",
    "right_wrist_yaw_link",
)
MJLAB_G1_JOINTS = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)


@pytest.fixture(scope="module")
def shipped() -> Dataset:
    return load_dataset(SHIPPED, feasible=None)


@pytest.fixture(scope="module")
def mjlab_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export") / "mjlab"
    export_dataset(SHIPPED, "mjlab", out, progress=False)
    return out


@pytest.fixture(scope="module")
def motions(mjlab_out: Path, shipped: Dataset) -> list[tuple[object, dict[str, np.ndarray]]]:
    """(plan, npz arrays) per exported motion, from the export's index."""
    index = json.loads((mjlab_out / "index.json").read_text())
    return [(shipped[m["job_id"]], dict(np.load(mjlab_out / m["file"]))) for m in index["motions"]]


def _interp(plan, times: np.ndarray) -> np.ndarray:
    """The plan's q (T, nq) interpolated linearly per coordinate at ``times``."""
    return np.stack([np.interp(times, plan.t, plan.q[:, i]) for i in range(plan.q.shape[1])], 1)


def _quat_world_rate(q0: np.ndarray, q1: np.ndarray, dt: float) -> np.ndarray:
    """World angular velocities (n, 3) turning unit quaternions q0 into q1 (w, x, y, z) in dt."""
    out = np.empty((len(q0), 3))
    for i, (a, b) in enumerate(zip(q0, q1, strict=True)):
        neg, rel = np.empty(4), np.empty(4)
        mujoco.mju_negQuat(neg, a)
        mujoco.mju_mulQuat(rel, b, neg)
        mujoco.mju_quat2Vel(out[i], rel, dt)
    return out


def test_mjlab_files_follow_mjlabs_contract(mjlab_out: Path, motions, shipped: Dataset) -> None:
    index = json.loads((mjlab_out / "index.json").read_text())
    assert index["fps"] == 50.0 and index["locked_joints"] == list(g1.DEFAULT_LOCKED_JOINTS)
    assert sorted(m["job_id"] for m in index["motions"]) == sorted(p.job_id for p in shipped)
    assert sorted(p.name for p in mjlab_out.iterdir()) == sorted(
        ["index.json", *(m["file"] for m in index["motions"])]
    )
    for plan, z in motions:
        k = int(np.floor(plan.duration / DT + 1e-9)) + 1  # one frame per policy step
        assert z["fps"].tolist() == [50.0]
        assert tuple(z["body_names"]) == MJLAB_G1_BODIES == tuple(index["body_names"])
        assert tuple(z["joint_names"]) == MJLAB_G1_JOINTS == g1.JOINT_NAMES
        shapes = {"joint_pos": (k, 29), "joint_vel": (k, 29), "body_quat_w": (k, 30, 4)}
        for key in MOTION_KEYS:
            assert z[key].dtype == np.float32 and np.all(np.isfinite(z[key])), key
            assert z[key].shape == shapes.get(key, (k, 30, 3)), key
        np.testing.assert_allclose(np.linalg.norm(z["body_quat_w"], axis=2), 1.0, atol=1e-6)


def test_mjlab_round_trip_joint_positions_and_base_pose(motions) -> None:
    for plan, z in motions:
        times = np.arange(len(z["joint_pos"])) * DT
        want = _interp(plan, times)  # the plan between knots, as the envs resample it
        cols = [g1.JOINT_NAMES.index(j) for j in g1.actuated_joints()]
        np.testing.assert_allclose(z["joint_pos"][:, cols], want[:, 7:], atol=1e-6, rtol=0)
        locked = [g1.JOINT_NAMES.index(j) for j in g1.DEFAULT_LOCKED_JOINTS]
        assert not np.any(z["joint_pos"][:, locked]) and not np.any(z["joint_vel"][:, locked])
        np.testing.assert_allclose(z["body_pos_w"][:, 0], want[:, 0:3], atol=1e-6, rtol=0)
        on_knot = np.flatnonzero(np.isclose(times[:, None], plan.t[None, :], atol=1e-9).any(1))
        assert len(on_knot) == plan.n_knots  # 40 ms knots: every second frame
        knot = np.searchsorted(plan.t, times[on_knot] - 1e-9)
        quat = z["body_quat_w"][on_knot, 0]  # (w, x, y, z); the plan's is (x, y, z, w)
        want_quat = plan.q[knot][:, [6, 3, 4, 5]] * np.sign(
            np.sum(quat * plan.q[knot][:, [6, 3, 4, 5]], axis=1, keepdims=True)
        )
        np.testing.assert_allclose(quat, want_quat, atol=1e-6, rtol=0)
        np.testing.assert_allclose(z["joint_pos"][on_knot][:, cols], plan.q[knot, 7:], atol=1e-6)
        np.testing.assert_allclose(z["joint_vel"][on_knot][:, cols], plan.v[knot, 6:], atol=1e-5)


def test_mjlab_body_fields_are_forward_kinematics(motions) -> None:
    model = build_mujoco_model(floor=False)
    data = mujoco.MjData(model)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in MJLAB_G1_BODIES]
    cols = [g1.JOINT_NAMES.index(j) for j in g1.actuated_joints()]
    for _, z in motions:
        for k in range(0, len(z["joint_pos"]), 7):
            data.qpos[0:3], data.qpos[3:7] = z["body_pos_w"][k, 0], z["body_quat_w"][k, 0]
            data.qpos[7:] = z["joint_pos"][k, cols]
            mujoco.mj_kinematics(model, data)
            np.testing.assert_allclose(z["body_pos_w"][k], data.xpos[ids], atol=2e-6)
            sign = np.sign(np.sum(z["body_quat_w"][k] * data.xquat[ids], axis=1, keepdims=True))
            np.testing.assert_allclose(z["body_quat_w"][k], sign * data.xquat[ids], atol=2e-6)


def test_mjlab_velocities_are_derivatives_of_positions(motions) -> None:
    for plan, z in motions:
        # joints move linearly between knots at the plan's v: backward differences are exact
        fd = np.diff(z["joint_pos"].astype(float), axis=0) / DT
        np.testing.assert_allclose(z["joint_vel"][1:], fd, atol=1e-4, rtol=0)
        # frames between knots: central differences over the knot interval, O(dt^2) off
        mid = np.arange(1, len(z["joint_pos"]) - 1, 2)
        pos, quat = z["body_pos_w"].astype(float), z["body_quat_w"].astype(float)
        lin = (pos[mid + 1] - pos[mid - 1]) / (2 * DT)
        ang = _quat_world_rate(quat[mid - 1].reshape(-1, 4), quat[mid + 1].reshape(-1, 4), 2 * DT)
        err_lin = np.abs(lin - z["body_lin_vel_w"][mid])
        err_ang = np.abs(ang.reshape(lin.shape) - z["body_ang_vel_w"][mid])
        tol = 0.05 if plan.feasibility.feasible else 1.0  # [m/s], [rad/s]; spiky infeasible
        assert err_lin.max() < tol and np.percentile(err_lin, 99) < 0.005, plan.job_id
        assert err_ang.max() < 10 * tol and np.percentile(err_ang, 99) < 0.05, plan.job_id


def test_mjlab_velocity_fields_match_finite_differences_tightly(shipped: Dataset) -> None:
    """A plan moving at constant joint rates and base velocity, sampled every 2 ms: central
    differences of the body poses are the exported body velocities to O(dt^2)."""
    full = shipped.select(feasible=True)[0]
    head = 26  # knots of the first second
    base = dataclasses.replace(
        full,
        t=full.t[:head],
        q=full.q[:head],
        v=full.v[:head],
        com=full.com[:head],
        tau=full.tau[: head - 1],
        contact_forces={ee: f[: head - 1] for ee, f in full.contact_forces.items()},
        phase_index=full.phase_index[:head],
    )
    rng = np.random.default_rng(0)
    t = base.t
    rates = rng.uniform(-0.8, 0.8, base.q.shape[1] - 7)  # [rad/s]
    lin = np.array([0.3, -0.1, 0.05])  # [m/s] world
    q = base.q.copy()
    q[:, 0:3] = base.q[0, 0:3] + t[:, None] * lin
    q[:, 3:7] = [0.0, 0.0, np.sin(0.3), np.cos(0.3)]  # yawed 0.6 rad, held
    q[:, 7:] = base.q[0, 7:] + t[:, None] * rates
    rot = np.array([[np.cos(0.6), -np.sin(0.6), 0], [np.sin(0.6), np.cos(0.6), 0], [0, 0, 1]])
    v = np.zeros_like(base.v)
    v[:, 0:3], v[:, 6:] = rot.T @ lin, rates  # base-frame linear velocity
    plan = dataclasses.replace(base, q=q, v=v)
    dt = 0.002
    z = motion_arrays(plan, build_mujoco_model(floor=False), shipped.meta.layout, dt=dt)
    n = np.arange(1, 400)
    fd_lin = (z["body_pos_w"][n + 1] - z["body_pos_w"][n - 1]) / (2 * dt)
    np.testing.assert_allclose(z["body_lin_vel_w"][n], fd_lin, atol=2e-5, rtol=0)
    quat = z["body_quat_w"]
    fd_ang = _quat_world_rate(quat[n - 1].reshape(-1, 4), quat[n + 1].reshape(-1, 4), 2 * dt)
    np.testing.assert_allclose(z["body_ang_vel_w"][n].reshape(-1, 3), fd_ang, atol=2e-5, rtol=0)
    np.testing.assert_allclose(z["body_lin_vel_w"][:, 0], np.broadcast_to(lin, (len(quat), 3)))


def test_kinematics_of_another_robot_are_refused(shipped: Dataset) -> None:
    plan = shipped[0]
    check_kinematics(plan, build_mujoco_model(floor=False))
    moved = dataclasses.replace(plan, com=plan.com + np.array([0.0, 0.0, 1e-3]))
    with pytest.raises(DatasetError, match=r"centre of mass differs by 1\.00e-03 m"):
        check_kinematics(moved, build_mujoco_model(floor=False))


def test_minari_round_trip(tmp_path: Path, monkeypatch, shipped: Dataset) -> None:
    minari = pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    r = export_dataset(SHIPPED, "minari", tmp_path / "cwbp" / "g1-v2", progress=False)
    assert (r.n_plans, r.n_skipped) == (5, 0)
    ds = minari.load_dataset("cwbp/g1-v2")
    assert ds.total_episodes == 5 and ds.spec.dataset_id == "cwbp/g1-v2"
    assert minari.MinariDataset(r.out / "data").total_steps == sum(p.n_knots - 1 for p in shipped)
    meta = ds.storage.metadata
    assert SHIPPED in meta["description"] and meta["cwbp"]["source"]["name"] == SHIPPED
    assert meta["cwbp"]["joint_names"] == list(shipped.meta.layout.joint_names)
    options = [m["options"] for m in ds.storage.get_episode_metadata(range(5))]
    seen = set()
    for ep, opt in zip(ds.iterate_episodes(), options, strict=True):
        plan = shipped[str(opt["job_id"])]
        seen.add(plan.job_id)
        assert (opt["testbed"], opt["sequence"], bool(opt["feasible"])) == (
            plan.testbed,
            plan.sequence,
            plan.feasibility.feasible,
        )
        assert str(opt["infeasible_reason"]) == plan.feasibility.reason
        obs = ep.observations
        q = np.stack([mj_to_pin_qpos(x) for x in obs["qpos"]])
        np.testing.assert_allclose(q, plan.q, atol=1e-12, rtol=0)
        v = np.stack([mj_to_pin_qvel(x, y) for x, y in zip(obs["qpos"], obs["qvel"], strict=True)])
        np.testing.assert_allclose(v, plan.v, atol=1e-9, rtol=0)
        np.testing.assert_array_equal(ep.actions, plan.tau)
        np.testing.assert_array_equal(obs["time"][:, 0], plan.t)
        np.testing.assert_array_equal(obs["com"], plan.com)
        np.testing.assert_array_equal(obs["phase"], plan.phase_index)
        active = plan.active_contacts[plan.phase_index]
        np.testing.assert_array_equal(obs["active_contacts"].astype(bool), active)
        np.testing.assert_array_equal(
            obs["contact_normals"], plan.contact_normals[plan.phase_index]
        )
        for ee, f in plan.contact_forces.items():
            np.testing.assert_array_equal(obs["contact_forces"][ee][:-1], f)
            np.testing.assert_array_equal(obs["contact_forces"][ee][-1], f[-1])
        steps = plan.n_knots - 1
        assert len(ep) == steps and not ep.rewards.any() and not ep.terminations.any()
        assert ep.truncations.tolist() == [False] * (steps - 1) + [True]
        for k in (0, steps // 2, steps):
            knot = {key: np.asarray(v[k]) for key, v in obs.items() if key != "contact_forces"}
            knot["contact_forces"] = {e: f[k] for e, f in obs["contact_forces"].items()}
            assert ds.observation_space.contains(knot), k
    assert seen == {p.job_id for p in shipped}


def _only(shipped: Dataset, path: Path, plans) -> Path:
    """A dataset file holding ``plans`` of the shipped dataset's metadata."""
    return write_dataset(path, dataclasses.replace(shipped.meta), list(plans))


def test_empty_selection_fails_and_writes_nothing(tmp_path: Path, shipped: Dataset, capsys) -> None:
    src = _only(shipped, tmp_path / "infeasible-v1.h5", shipped.select(feasible=False))
    out = tmp_path / "exports" / "mjlab"
    code = main(["export", str(src), "--format", "mjlab", "--out", str(out), "--feasible-only"])
    err = capsys.readouterr().err
    assert code == 2 and "nothing to export" in err and "no feasible plan (of 1)" in err
    assert not out.exists() and not out.parent.exists()


def test_unknown_format_fails_and_writes_nothing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    with pytest.raises(ExportError, match=r"unknown export format 'csv'; valid: minari, mjlab"):
        export_dataset(SHIPPED, "csv", out)
    with pytest.raises(SystemExit) as exc:
        main(["export", SHIPPED, "--format", "csv", "--out", str(out)])
    assert exc.value.code == 2 and "invalid choice: 'csv'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_existing_output_and_corrupt_dataset_fail(tmp_path: Path, capsys) -> None:
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("mine")
    assert main(["export", SHIPPED, "--format", "mjlab", "--out", str(taken)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert [p.name for p in taken.iterdir()] == ["keep.txt"]

    data = resolve_dataset(SHIPPED).path.read_bytes()
    bad = tmp_path / "broken-v1.h5"
    bad.write_bytes(data[: len(data) // 2])
    out = tmp_path / "out"
    assert main(["export", str(bad), "--format", "mjlab", "--out", str(out)]) == 2
    assert "truncated" in capsys.readouterr().err and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken-v1.h5", "taken"]


def test_minari_refuses_plans_without_torques_and_cleans_up(tmp_path: Path, shipped) -> None:
    pytest.importorskip("minari")
    hole, stairs = shipped.select(testbed="Hole")[0], shipped.select(testbed="TiltedStairs")[0]
    kinematic = dataclasses.replace(
        stairs, plan_kind="kinematic-guide-ik", tau=None, contact_forces=None
    )
    src = _only(shipped, tmp_path / "mixed-v1.h5", [hole, kinematic])  # kinematic one second
    with pytest.raises(ExportError, match=f"plans {stairs.job_id} are kinematic-guide-ik"):
        export_dataset(src, "minari", tmp_path / "new" / "g1-v1", progress=False)
    with pytest.raises(ExportError, match="a Minari dataset folder is named NAME-vN"):
        export_dataset(src, "minari", tmp_path / "minari", progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mixed-v1.h5", "mixed-v1.h5.sha256"]


def test_cli_exports_feasible_plans(tmp_path: Path, capsys, shipped: Dataset) -> None:
    out = tmp_path / "motions"
    argv = ["export", SHIPPED, "--format", "mjlab", "--out", str(out), "--feasible-only"]
    assert main([*argv, "--no-progress"]) == 0
    assert f"{out}: 4 plans as mjlab (1 infeasible left out)" in capsys.readouterr().out
    index = json.loads((out / "index.json").read_text())
    assert {m["job_id"] for m in index["motions"]} == {
        p.job_id for p in shipped.select(feasible=True)
    }
    assert index["feasible_only"] and all(m["feasible"] for m in index["motions"])
