"""The training examples: a two-iteration SB3 PPO run and a two-iteration rsl-rl run on
every env finish and write checkpoints that `cwbp_gym.evaluate` loads; a checkpoint for
another observation size is refused. Tiny networks and rollouts keep CI fast; the
scripts' defaults are the paper's sizes."""

from __future__ import annotations

import csv
import json

import pytest

from cwbp_gym.envs.registration import ENV_IDS
from cwbp_gym.evaluate import CheckpointError, evaluate

from .conftest import load_example

pytest.importorskip("stable_baselines3")
pytest.importorskip("rsl_rl")

HOLE = "G1ConfinedTrack-Hole-v0"
#: A different policy observation size (two look-ahead offsets instead of four).
SHORTER = {"observation": {"lookahead_steps": [0, 10]}}


def sb3_run(env_id: str, dataset, out, *extra: str):
    train = load_example("train_sb3_ppo").train
    return train(["--env", env_id, "--dataset", str(dataset), "--out", str(out), "--seed", "1",
                  "--n-envs", "2", "--vec", "dummy", "--n-steps", "8", "--batch-size", "8",
                  "--n-epochs", "1", "--actor", "16", "--critic", "16", "--total-steps", "32",
                  "--checkpoint-every", "16", "--verbose", "0", *extra])  # fmt: skip


def rsl_run(env_id: str, dataset, out, *extra: str):
    train = load_example("train_rsl_rl").train
    sets = ["env.num_envs=2", "num_steps_per_env=8", "actor.hidden_dims=[16]",
            "critic.hidden_dims=[16]", "algorithm.num_learning_epochs=1",
            "algorithm.num_mini_batches=1"]  # fmt: skip
    args = [a for s in sets for a in ("--set", s)]
    return train(["--env", env_id, "--dataset", str(dataset), "--out", str(out), "--seed", "1",
                  "--total-steps", "32", *args, *extra])  # fmt: skip


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_sb3_two_iterations(env_id: str, train_dataset, tmp_path) -> None:
    from stable_baselines3 import PPO

    path = sb3_run(env_id, train_dataset, tmp_path)
    assert path == tmp_path / "model.zip" and path.exists()
    assert PPO.load(path).num_timesteps == 32  # 2 iterations x 2 envs x 8 steps
    assert sorted(p.name for p in (tmp_path / "checkpoints").glob("*.zip")) == [
        "ppo_16_steps.zip", "ppo_32_steps.zip"]  # fmt: skip
    assert any((tmp_path / "tb").rglob("events.out.tfevents.*"))
    assert json.loads((tmp_path / "train_config.json").read_text())["env"] == env_id


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_rsl_rl_two_iterations(env_id: str, train_dataset, tmp_path) -> None:
    last = rsl_run(env_id, train_dataset, tmp_path)
    assert last == tmp_path / "model_1.pt" and (tmp_path / "model_0.pt").exists()
    assert (tmp_path / "policy.pt").exists() and any(tmp_path.glob("events.out.tfevents.*"))
    cfg = json.loads((tmp_path / "train_config.json").read_text())
    assert cfg["obs_groups"] == {"actor": ["policy"], "critic": ["critic"]}
    assert cfg["cwbp"]["iterations"] == 2 and cfg["cwbp"]["env_id"] == env_id
    assert cfg["cwbp"]["env"]["vectorization"] == "batched"  # the batched env by default


def test_rsl_rl_num_envs_and_device(train_dataset, tmp_path) -> None:
    """``--num-envs``/``--device`` size and place the batched env; "sync" runs single envs."""
    last = rsl_run(HOLE, train_dataset, tmp_path / "b", "--num-envs", "4", "--device", "cpu")
    cfg = json.loads((tmp_path / "b" / "train_config.json").read_text())
    assert cfg["cwbp"]["steps_per_iteration"] == 4 * 8 and last.name == "model_0.pt"
    last = rsl_run(HOLE, train_dataset, tmp_path / "s", "--set", 'env.vectorization="sync"')
    assert last == tmp_path / "s" / "model_1.pt"
    with pytest.raises(SystemExit, match="vectorization"):
        rsl_run(HOLE, train_dataset, tmp_path / "x", "--set", 'env.vectorization="ray"')


def test_default_sizes_are_the_papers() -> None:
    sb3 = load_example("train_sb3_ppo").parse_args([])
    assert (sb3.actor, sb3.critic) == ("1024,512,256", "2048,1024,512")
    rsl = load_example("train_rsl_rl")
    cfg = rsl.load_config(rsl.DEFAULT_CONFIG, ["env.num_envs=3", "run_name=x"])
    assert cfg["actor"]["hidden_dims"] == [1024, 512, 256]
    assert cfg["critic"]["hidden_dims"] == [2048, 1024, 512]
    assert cfg["env"]["num_envs"] == 3 and cfg["run_name"] == "x"


@pytest.mark.parametrize("library", ["sb3", "rsl_rl"])
def test_checkpoints_evaluate_and_other_sizes_are_refused(library, train_dataset, tmp_path):
    run = sb3_run if library == "sb3" else rsl_run
    path = run(HOLE, train_dataset, tmp_path, "--eval-every", "16" if library == "sb3" else "1",
               "--eval-episodes", "1")  # fmt: skip
    with (tmp_path / "curve.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["env_steps"]) for r in rows] == [16, 32]
    assert all(0.0 <= float(r["eval_traversal_rate"]) <= 1.0 for r in rows)
    png = load_example("plot_learning_curve").plot(tmp_path / "curve.csv", tmp_path / "c.png")
    assert png.stat().st_size > 0
    checkpoints = [path] + ([tmp_path / "policy.pt"] if library == "rsl_rl" else [])
    for ckpt in checkpoints:
        trust = ckpt.name == "policy.pt"  # TorchScript is code: it loads only on trust
        rep = evaluate(HOLE, ckpt, episodes=1, dataset=train_dataset, progress=False,
                       trust_checkpoint=trust)  # fmt: skip
        assert rep["episodes"] == 1 and rep["policy"] == str(ckpt)
        with pytest.raises(CheckpointError, match=r"size 454.*has size 362"):
            evaluate(HOLE, ckpt, episodes=1, dataset=train_dataset, config=SHORTER,
                     trust_checkpoint=trust)  # fmt: skip


@pytest.mark.slow
def test_sb3_subprocess_workers(train_dataset, tmp_path) -> None:
    """The script's default vector env: one forkserver worker per env."""
    path = sb3_run(HOLE, train_dataset, tmp_path, "--vec", "subproc")
    assert path.exists()
