"""A development dataset of standing plans (2 s) for the evaluation tests. ``cwbp_gym`` is
imported first so that its ``MUJOCO_GL`` default holds before MuJoCo is imported."""

from __future__ import annotations

from pathlib import Path

import pytest

import cwbp_gym  # noqa: F401
from cwbp_gym.envs.devdata import write_dev_dataset


@pytest.fixture(scope="session")
def eval_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dev_dataset(tmp_path_factory.mktemp("evaldata") / "dev.h5", duration=2.0)
