"""Every registry testbed has an env: a user's testbed, planned by a tiny planner job with
`cwbp-planner build-dataset`, is made by id (and by `G1ConfinedTrack-v0`), resets and steps;
registration at import stays cheap and survives broken or missing registries."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from cwbp_gym.envs.registration import (
    DEFAULT_DATASET,
    ENV_IDS,
    TESTBED_ARG_ID,
    env_id,
    register_envs,
    registry_env_ids,
)
from cwbp_gym.registry import ENV_VAR

_spec = importlib.util.spec_from_file_location(
    "user_registry_envs", Path(__file__).parents[1] / "registry" / "user_registry.py"
)
user = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(user)


# ---- the tiny planner job: the G1 standing at the spec's start for 1.5 s -------------------
def describe_planner():
    from cwbp_gym.envs.devdata import dev_layout
    from cwbp_gym.robot import g1
    from cwbp_planner.build.jobs import PlannerDescription

    return PlannerDescription(
        layout=dev_layout(), robot_model_hash=g1.model_hash(), planner_config={"tiny": 1}
    )


def run_job(spec):
    from cwbp_gym.envs.devdata import standing_plan

    return standing_plan(
        testbed=spec.testbed,
        sequence=spec.sequence,
        knee_style=spec.knee_style,
        base_xy=spec.initial_base_xy,
        duration=1.5,
        rate=50.0,
    )


@pytest.fixture
def user_registry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = user.make_user_registry(tmp_path / "registry")
    monkeypatch.setenv(ENV_VAR, str(root))
    return root


@pytest.fixture
def narrow_dataset(user_registry: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> Path:
    """``build-dataset --testbeds Narrow --out narrow.h5`` with the tiny job (2 plans)."""
    pytest.importorskip("cwbp_planner")
    from cwbp_planner.cli import main

    out = tmp_path / "narrow.h5"
    args = ["build-dataset", "--testbeds", user.TESTBED, "--trials", "2", "--out", str(out)]
    job = f"{Path(__file__).resolve()}:run_job"
    assert main([*args, "--executor", "serial", "--job-fn", job, "--no-progress"]) == 0
    assert "the dataset is named 'narrow-v1'" in capsys.readouterr().out
    return out


def _steps(env: gym.Env, n: int = 5) -> None:
    obs, info = env.reset(seed=0)
    assert env.unwrapped.testbed.name == user.TESTBED and info["plan"]
    for _ in range(n):
        obs, reward, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
        assert np.isfinite(obs["policy"]).all() and np.isfinite(reward)


def test_user_testbed_env_resets_and_steps(narrow_dataset: Path) -> None:
    assert user.ENV_ID in register_envs()
    assert env_id(user.TESTBED) == user.ENV_ID
    spec = gym.spec(user.ENV_ID)
    assert spec.kwargs["testbed"] == user.TESTBED
    env = gym.make(user.ENV_ID, dataset=str(narrow_dataset), dr=False)
    try:
        _steps(env)
        assert len(env.unwrapped.plans) == 2
    finally:
        env.close()
    env = gym.make(TESTBED_ARG_ID, testbed=user.TESTBED, dataset=str(narrow_dataset))
    try:
        _steps(env)
    finally:
        env.close()


def test_testbed_arg_id_lists_the_testbeds(user_registry: Path) -> None:
    with pytest.raises(ValueError, match=r"give testbed=NAME; valid: \['Hole', 'Narrow'"):
        gym.make(TESTBED_ARG_ID)
    with pytest.raises(ValueError, match=r"no env for testbed 'Narow'; valid: \['Hole', 'Narrow'"):
        env_id("Narow")


def test_paper_ids_are_unchanged(user_registry: Path) -> None:
    ids = registry_env_ids()
    assert list(ids)[:3] == list(ENV_IDS) and ids[user.ENV_ID] == user.TESTBED
    for i, testbed in ENV_IDS.items():
        assert gym.spec(i).kwargs == {"testbed": testbed, "dataset": DEFAULT_DATASET}


def _import_registers(registry: Path) -> str:
    code = (
        "import sys, cwbp_gym, gymnasium; "
        "assert 'mujoco' not in sys.modules and 'h5py' not in sys.modules, 'heavy import'; "
        "print(sorted(i for i in gymnasium.registry if i.startswith('G1ConfinedTrack')))"
    )
    env = {**os.environ, ENV_VAR: str(registry)}
    return subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env
    ).stdout


def test_import_registers_registry_testbeds_cheaply(user_registry: Path, tmp_path: Path) -> None:
    user.edit(user_registry, "testbeds/Narrow.toml", "[domain]", "[domain")  # not TOML
    (user_registry / "testbeds" / "Door-2.toml").write_text("")  # no valid env id: left out
    out = _import_registers(user_registry)
    assert user.ENV_ID in out and "Door-2" not in out and "G1ConfinedTrack-Hole-v0" in out
    out = _import_registers(tmp_path / "nowhere")  # no registry: the paper's ids
    assert "G1ConfinedTrack-TiltedStairs-v0" in out and user.ENV_ID not in out
