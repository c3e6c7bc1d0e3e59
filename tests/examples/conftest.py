"""Fixtures of the example tests: a development dataset (standing plans, 1 s) and the
example scripts loaded as modules (``examples/`` is not a package)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

import cwbp_gym  # noqa: F401  (MUJOCO_GL default before MuJoCo is imported)
from cwbp_gym.envs.devdata import write_dev_dataset

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def load_example(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"cwbp_example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def train_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dev_dataset(tmp_path_factory.mktemp("traindata") / "dev.h5", duration=1.0)
