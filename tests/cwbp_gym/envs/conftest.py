"""Fixtures of the env tests: a small development dataset of standing plans (2 s, every
sequence of every testbed) and an env factory. ``cwbp_gym`` is imported first so that
its ``MUJOCO_GL`` default holds before MuJoCo is imported."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest

import cwbp_gym  # noqa: F401
from cwbp_gym.envs.devdata import write_dev_dataset
from cwbp_gym.envs.registration import ENV_IDS

ALL_IDS = list(ENV_IDS)


@pytest.fixture(scope="session")
def dev_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Standing plans, 2 s at 100 Hz knots (100 policy steps)."""
    return write_dev_dataset(tmp_path_factory.mktemp("envdata") / "dev.h5", duration=2.0)


@pytest.fixture
def make_env(dev_dataset: Path):
    """``make_env(env_id, **kwargs)``: `gymnasium.make` on the development dataset."""
    envs = []

    def make(env_id: str, **kwargs) -> gym.Env:
        env = gym.make(env_id, dataset=str(dev_dataset), **kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()
