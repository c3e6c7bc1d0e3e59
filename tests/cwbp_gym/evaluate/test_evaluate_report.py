"""`cwbp_gym.evaluate.evaluate` on the zero policy: report fields, the success definition,
DR/push switches, videos, policy loading errors and the ``cwbp-gym evaluate`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cwbp_gym import cli
from cwbp_gym.envs.registration import ENV_IDS
from cwbp_gym.evaluate import ERRORS, CheckpointError, SuccessCriterion, evaluate, load_policy

HOLE = "G1ConfinedTrack-Hole-v0"
FIELDS = {"env_id", "policy", "episodes", "dr", "pushes", "dataset", "seed", "success_criterion",
          "traversal_rate", "successes", "falls", "fall_rate", "ends", "mean_tracking_error",
          "final_tracking_error", "error_units", "mean_return", "mean_episode_time",
          "per_episode", "videos", "wall_s"}  # fmt: skip
#: Terminations that never fire: every episode runs to the plan's end.
NO_TERMINATION = {"termination": {"max_base_drop": 10.0, "max_tilt": 3.2, "torso_contact": False}}


@pytest.mark.parametrize("env_id", list(ENV_IDS))
@pytest.mark.parametrize("dr", [False, True])
def test_zero_policy_report(env_id: str, dr: bool, eval_dataset, tmp_path) -> None:
    rep = evaluate(env_id, "zero", episodes=2, dr=dr, dataset=eval_dataset, out_dir=tmp_path,
                   progress=False)  # fmt: skip
    assert FIELDS <= set(rep) and rep["episodes"] == 2 and rep["dr"] is dr
    assert rep["pushes"] is dr and rep["policy"] == "zero"
    assert 0.0 <= rep["traversal_rate"] <= 1.0 and rep["successes"] <= 2
    assert sum(rep["ends"].values()) == 2 and rep["falls"] <= 2
    assert set(rep["mean_tracking_error"]) == set(ERRORS)
    assert all(np.isfinite(v) and v >= 0 for v in rep["mean_tracking_error"].values())
    ep = rep["per_episode"][0]
    assert ep["end"] in ("plan_end", "root_fall", "excessive_tilt", "torso_contact",
                         "sim_unstable")  # fmt: skip
    assert 0 < ep["steps"] <= round(ep["plan_duration"] / 0.02) and ep["sequence"]
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["traversal_rate"] == rep["traversal_rate"]


def test_success_definition(eval_dataset) -> None:
    """Without terminations every episode reaches the plan's end; success then hinges on
    the final tracking errors (the zero-residual robot has fallen over by then)."""
    kw = {"episodes": 2, "dr": False, "dataset": eval_dataset, "config": NO_TERMINATION,
          "progress": False}  # fmt: skip
    strict = evaluate(HOLE, **kw)
    assert strict["ends"] == {"plan_end": 2} and strict["traversal_rate"] == 0.0
    assert strict["final_tracking_error"]["base_position"] > 0.15
    loose = evaluate(HOLE, criterion=SuccessCriterion(max_base_error=10, max_frame_error=10), **kw)
    assert loose["traversal_rate"] == 1.0 and loose["falls"] == 0


def test_zero_policy_is_deterministic(eval_dataset) -> None:
    a, b = (evaluate(HOLE, episodes=2, dataset=eval_dataset, progress=False) for _ in range(2))
    assert a["per_episode"] == b["per_episode"]


def test_pushes_switch_independently_of_dr(eval_dataset) -> None:
    rep = evaluate(HOLE, episodes=1, dr=False, pushes=True, dataset=eval_dataset,
                   progress=False)  # fmt: skip
    assert rep["dr"] is False and rep["pushes"] is True


def test_video(eval_dataset, tmp_path) -> None:
    try:
        rep = evaluate(HOLE, episodes=1, dr=False, dataset=eval_dataset, out_dir=tmp_path,
                       videos=1, video_size=(64, 48), progress=False,
                       config={"termination": {"max_tilt": 0.01}})  # a few frames  # fmt: skip
    except Exception as exc:  # no OpenGL backend on this machine
        if "gl" in str(exc).lower() or "render" in str(exc).lower():
            pytest.skip(f"offscreen rendering unavailable: {exc}")
        raise
    assert len(rep["videos"]) == 1
    video = tmp_path / rep["videos"][0].rsplit("/", 1)[-1]
    assert video.stat().st_size > 0 and video.suffix in (".gif", ".mp4")


def test_policy_errors(tmp_path) -> None:
    act = load_policy("zero", 454, 27)
    assert np.array_equal(act(np.ones(454, np.float32)), np.zeros(27))
    with pytest.raises(CheckpointError, match="neither 'zero' nor a checkpoint"):
        load_policy(tmp_path / "missing.zip", 454, 27)
    (tmp_path / "p.onnx").write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"unknown checkpoint type '\.onnx'"):
        load_policy(tmp_path / "p.onnx", 454, 27)
    with pytest.raises(ValueError, match="episodes"):
        evaluate(HOLE, episodes=0)
    with pytest.raises(ValueError, match="out_dir"):
        evaluate(HOLE, episodes=1, videos=1)


def test_rsl_rl_checkpoint_of_another_size_is_refused(tmp_path) -> None:
    torch = pytest.importorskip("torch")
    sd = {"mlp.0.weight": torch.zeros(8, 100), "mlp.0.bias": torch.zeros(8),
          "mlp.2.weight": torch.zeros(27, 8), "mlp.2.bias": torch.zeros(27)}  # fmt: skip
    torch.save({"actor_state_dict": sd}, tmp_path / "model_0.pt")
    with pytest.raises(CheckpointError, match=r"size 100.*has size 454"):
        load_policy(tmp_path / "model_0.pt", 454, 27)
    torch.save({"weights": sd}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not an rsl-rl checkpoint"):
        load_policy(tmp_path / "other.pt", 454, 27)


def test_cli(eval_dataset, tmp_path, capsys) -> None:
    code = cli.main(["evaluate", "--env", HOLE, "--episodes", "1", "--dr", "off", "--dataset",
                     str(eval_dataset), "--out", str(tmp_path), "--quiet"])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "traversal 0/1" in out or "traversal 1/1" in out
    assert (tmp_path / "report.json").exists() and str(tmp_path / "report.json") in out
    with pytest.raises(SystemExit):
        cli.main(["evaluate", "--env", HOLE, "--dr", "maybe"])
    assert cli.main(["evaluate", "--env", HOLE, "--policy", "nope.zip", "--dataset",
                     str(eval_dataset)]) == 2  # fmt: skip
    assert "neither 'zero' nor a checkpoint" in capsys.readouterr().err
