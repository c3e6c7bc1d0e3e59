"""`cwbp_gym.plan_video` and ``cwbp-gym render-plan``: frames per duration, the state of
each frame (through MuJoCo forward kinematics), arrows only where forces are stored,
the poster's panels and the errors of bad input. Small plans (1 s) at 160 x 120 px."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

import cwbp_gym
from cwbp_gym import cli
from cwbp_gym.dataset import (
    DatasetMeta,
    Feasibility,
    FrameReference,
    Plan,
    git_revision,
    load_dataset,
    write_dataset,
)
from cwbp_gym.envs.devdata import dev_layout, standing_plan
from cwbp_gym.errors import CwbpError, DatasetError
from cwbp_gym.plan_video import PlanRenderer, load_plan, render_plan
from cwbp_gym.registry import definition_hash, load_testbed
from cwbp_gym.robot import g1
from cwbp_gym.robot.state import pin_to_mj_qpos
from cwbp_gym.scenes import build_scene_model

SIZE = {"width": 160, "height": 120}
TESTBED, SEQUENCE = "Hole", "hole_step_over"
RATE, DURATION = 20.0, 1.0  # [1/s] knots, [s]


def _renderer(plan: Plan, **kwargs) -> PlanRenderer:
    try:
        return PlanRenderer(plan, dev_layout(), **{**SIZE, **kwargs})
    except CwbpError as exc:
        if "cannot render offscreen" in str(exc):
            pytest.skip(f"no offscreen GL backend here: {exc}")
        raise


def _ids(spec: str) -> dict:
    digest = hashlib.sha256(spec.encode()).hexdigest()
    return {"job_spec": spec, "spec_hash": digest, "job_id": digest[:16]}


def _moving_plan() -> Plan:
    """The standing plan set in motion: the base moves 0.3 m along x and turns 0.6 rad in
    yaw, the joints swing; two phases (both feet, then the left foot alone)."""
    x0, y0 = load_testbed(TESTBED).start.base_xy
    plan = standing_plan(
        testbed=TESTBED, sequence=SEQUENCE, knee_style="default", base_xy=(x0, y0),
        duration=DURATION, rate=RATE,
    )  # fmt: skip
    t, q = plan.t, plan.q.copy()
    yaw = 0.6 * t / DURATION
    q[:, 0] += 0.3 * t / DURATION
    q[:, 3:7] = np.stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)  # x, y, z, w
    q[:, 7:] += 0.2 * np.sin(2 * np.pi * t[:, None] + np.arange(q.shape[1] - 7))
    half = t >= DURATION / 2
    forces = {ee: f.copy() for ee, f in plan.contact_forces.items()}
    forces["right_foot"][half[:-1]] = 0.0
    forces["left_foot"][half[:-1], 2] *= 2.0
    torso = plan.frame_refs["torso"].control_points[0, 0]
    refs = dict(plan.frame_refs)
    refs["torso"] = FrameReference(
        control_points=np.stack([torso, torso + np.array([0.3, 0.0, 0.0])])[None],
        segment_times=t[[0, -1]],
    )
    return dataclasses.replace(
        plan, **_ids('{"test": "moving"}'), q=q, contact_forces=forces, frame_refs=refs,
        phase_index=half.astype(np.int16),
        active_contacts=np.array([[True, True, False, False], [True, False, False, False]]),
        contact_normals=np.array([plan.contact_normals[0]] * 2),
    )  # fmt: skip


def _kinematic(plan: Plan) -> Plan:
    """The same motion as a kinematic guide plan: no torques, no forces."""
    return dataclasses.replace(
        plan, **_ids('{"test": "kinematic"}'), plan_kind="kinematic-guide-ik", tau=None,
        contact_forces=None,
    )  # fmt: skip


@pytest.fixture(scope="module")
def plans() -> tuple[Plan, Plan]:
    moving = _moving_plan()
    return moving, _kinematic(moving)


@pytest.fixture(scope="module")
def dataset(plans, tmp_path_factory: pytest.TempPathFactory) -> Path:
    meta = DatasetMeta(
        name="cwbp-plan-video-test-v1",
        layout=dev_layout(),
        robot_model_hash=g1.model_hash(),
        planner_config={"generator": "tests/cwbp_gym/test_plan_video.py"},
        testbed_hashes={TESTBED: load_testbed(TESTBED).definition_hash},
        sequence_hashes={f"{TESTBED}/{SEQUENCE}": definition_hash("sequence", SEQUENCE)},
        package_version=cwbp_gym.__version__,
        git_revision=git_revision(),
    )
    return write_dataset(tmp_path_factory.mktemp("planvideo") / "plans.h5", meta, list(plans))


@pytest.fixture(scope="module")
def moving_renderer(plans):
    r = _renderer(plans[0], fps=10.0)
    yield r
    r.close()


@pytest.mark.parametrize("fps", [10.0, 7.0, 30.0])
def test_frames_cover_the_duration_at_the_fps(plans, fps):
    with _renderer(plans[0], fps=fps) as r:
        assert r.n_frames == math.floor(DURATION * fps + 1e-9) + 1


def test_video_has_one_frame_per_step(dataset, tmp_path):
    import imageio_ffmpeg

    try:
        r = render_plan(dataset, 0, out=tmp_path / "p.mp4", fps=10.0, **SIZE)
    except CwbpError as exc:
        pytest.skip(f"no offscreen GL backend here: {exc}")
    assert r.frames == 11 and r.poster is None and r.video == tmp_path / "p.mp4"
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(r.video))
    assert frames == 11 and seconds == pytest.approx(1.1, abs=0.05)  # real time


def _fk(model: mujoco.MjModel, qpos: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data


def test_frame_state_is_the_plan_state(plans, moving_renderer):
    """At knot times the frame's kinematics are the plan's q (Pinocchio order in the file);
    the base heading is the yaw put in the plan, not only the same conversion twice."""
    plan, r = plans[0], moving_renderer
    model = build_scene_model(TESTBED)
    sites = [model.site(f).id for f in g1.PLANNING_FRAMES]
    root = model.body(g1.ROOT_BODY).id
    for k in (0, 3, 7, 10):
        frame = r.render(k)  # state set while rendering
        assert frame.shape == (120, 160, 3)
        want = _fk(model, pin_to_mj_qpos(plan.q[2 * k]))  # t_k = k / 10 = knot 2k at 20 Hz
        np.testing.assert_allclose(r.data.site_xpos[sites], want.site_xpos[sites], atol=1e-9)
        np.testing.assert_allclose(r.data.xpos[root], plan.q[2 * k, :3], atol=1e-9)
        x_axis = r.data.xmat[root].reshape(3, 3)[:, 0]
        assert math.atan2(x_axis[1], x_axis[0]) == pytest.approx(0.6 * k / 10, abs=1e-9)


def test_frames_between_knots_interpolate(plans):
    plan = plans[0]
    with _renderer(plan, fps=8.0) as r:  # t_1 = 0.125 s: half way between knots 2 and 3
        r.set_state(1)
        np.testing.assert_allclose(r.data.qpos[7:], (plan.q[2, 7:] + plan.q[3, 7:]) / 2, atol=1e-12)
        np.testing.assert_allclose(r.data.qpos[0], (plan.q[2, 0] + plan.q[3, 0]) / 2, atol=1e-12)


def _count(scene: mujoco.MjvScene, kind: mujoco.mjtGeom) -> int:
    return sum(scene.geoms[i].type == kind for i in range(scene.ngeom))


def test_arrows_are_the_stored_forces(plans, moving_renderer):
    r, arrow = moving_renderer, mujoco.mjtGeom.mjGEOM_ARROW
    r.render(2)  # phase 0: both feet carry half the weight
    assert set(r.arrows(2)) == {"left_foot", "right_foot"} and _count(r.scene, arrow) == 2
    tail, tip = r.arrows(2)["left_foot"]
    assert tip - tail == pytest.approx([0, 0, 0.25])  # m g / 2 at 0.5 m per m g
    r.render(8)  # phase 1: the left foot alone, the whole weight
    assert set(r.arrows(8)) == {"left_foot"} and _count(r.scene, arrow) == 1
    assert "contacts LF" in r.caption(8)[1] and "phase 2/2" in r.caption(8)[1]


def test_kinematic_guide_plan_renders_without_arrows(plans):
    with _renderer(plans[1], fps=10.0) as r:
        for k in (0, 8):
            frame = r.render(k)
            assert frame.std() > 5.0  # a picture, not a blank frame
            assert r.arrows(k) == {} and _count(r.scene, mujoco.mjtGeom.mjGEOM_ARROW) == 0
            assert _count(r.scene, mujoco.mjtGeom.mjGEOM_SPHERE) >= 1  # the contacts still


def test_side_view_and_guides(plans):
    with _renderer(plans[0], fps=10.0, side=True, ghost=True) as r:
        assert r.render(0).shape == (120, 320, 3)
        # the torso guide is a 0.3 m line (79 segments); the others are points (no segment)
        assert _count(r.scene, mujoco.mjtGeom.mjGEOM_CAPSULE) == 79
        assert "lines: guides" in r.caption(0)[2]


def test_infeasible_plans_are_labelled(plans):
    bad = Feasibility(
        feasible=False, reason="penetration 0.117 m > 0.025 m", dynamics_defect=0.2,
        max_penetration=0.117, joint_limit_violation=0.0, torque_limit_violation=0.0,
        friction_cone_violation=0.0,
    )  # fmt: skip
    with _renderer(dataclasses.replace(plans[0], feasibility=bad)) as r:
        assert "INFEASIBLE: penetration 0.117 m > 0.025 m" in r.caption(0)[0]


def test_poster_has_a_panel_per_phase(dataset, tmp_path):
    from PIL import Image

    try:
        r = render_plan(dataset, 0, out=None, poster=tmp_path / "p.png", panel=(160, 120))
    except CwbpError as exc:
        pytest.skip(f"no offscreen GL backend here: {exc}")
    assert r.video is None and r.frames == 0
    img = Image.open(r.poster)
    assert img.size == (2 * 160, 120 + 22 + 36)  # two phases; phase band, title band


def test_bad_plan_or_dataset_raise_dataset_errors(plans, dataset, tmp_path):
    stored = load_dataset(dataset, feasible=None).plans  # in file order
    assert load_plan(dataset, 1)[0].job_id == load_plan(dataset, "1")[0].job_id == stored[1].job_id
    assert load_plan(dataset, plans[1].job_id)[0].plan_kind == "kinematic-guide-ik"
    with pytest.raises(DatasetError, match=r"no plan 2; it holds 2 plan\(s\), indices 0..1"):
        load_plan(dataset, 2)
    with pytest.raises(DatasetError, match="no plan with job id 'beef'; its plans: 0 hole_step"):
        load_plan(dataset, "beef")
    with pytest.raises(DatasetError, match="no such dataset file"):
        load_plan(tmp_path / "missing.h5")
    broken = tmp_path / "broken.h5"
    broken.write_bytes(b"not an HDF5 file")
    with pytest.raises(DatasetError, match=r"broken\.h5"):
        load_plan(broken)
    with pytest.raises(CwbpError, match="need fps > 0"):
        PlanRenderer(load_plan(dataset, 0)[0], dev_layout(), fps=0.0)


def test_cli_render_plan(dataset, tmp_path, capsys):
    out = tmp_path / "k.mp4"
    args = ["render-plan", "--dataset", str(dataset), "--plan", "1", "--out", str(out)]
    code = cli.main([*args, "--fps", "5", "--width", "160", "--height", "120"])
    captured = capsys.readouterr()
    if code == 2 and "cannot render offscreen" in captured.err:
        pytest.skip("no offscreen GL backend here")
    assert code == 0, captured.err
    assert out.is_file() and out.with_suffix(".png").is_file()
    assert "video: " in captured.out and "6 frames at 5 fps, kinematic" in captured.out
    assert cli.main(["render-plan", "--dataset", str(dataset), "--plan", "7"]) == 2
    assert "no plan 7; it holds 2 plan(s)" in capsys.readouterr().err


def test_without_gl_the_error_says_how_to_fix_it(plans, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("no EGL display")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    with pytest.raises(CwbpError, match=r"cannot render offscreen.*MUJOCO_GL=osmesa"):
        PlanRenderer(plans[0], dev_layout(), **SIZE)
