"""Fixtures of the batched-env tests: the env tests' development dataset (standing plans,
2 s, every sequence of every testbed), batched-env factories for each backend and the
single env they are held to. MuJoCo Warp runs on its CPU device (kernels compile once per
machine, then load from Warp's cache); its tests are skipped without the ``warp`` extra."""

from __future__ import annotations

from pathlib import Path

import pytest

import cwbp_gym  # noqa: F401
from cwbp_gym.envs.devdata import write_dev_dataset

BACKENDS = ["mujoco", "warp"]


@pytest.fixture(scope="session")
def dev_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Standing plans, 2 s at 100 Hz knots (100 policy steps)."""
    return write_dev_dataset(tmp_path_factory.mktemp("vecdata") / "dev.h5", duration=2.0)


def need_backend(backend: str) -> None:
    if backend == "warp":
        wp = pytest.importorskip("warp")
        pytest.importorskip("mujoco_warp")
        wp.config.quiet = True


@pytest.fixture
def make_vec(dev_dataset: Path):
    """``make_vec(testbed, num_envs, backend="mujoco", **kwargs)`` on the dev dataset."""
    from cwbp_gym.vec import G1ConfinedTrackVecEnv

    envs = []

    def make(testbed: str, num_envs: int, backend: str = "mujoco", **kwargs):
        need_backend(backend)
        kwargs.setdefault("dataset", str(dev_dataset))
        env = G1ConfinedTrackVecEnv(testbed, num_envs=num_envs, backend=backend, **kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()


@pytest.fixture
def make_single(dev_dataset: Path):
    from cwbp_gym.envs.g1_confined_track import G1ConfinedTrackEnv

    def make(testbed: str, **kwargs):
        kwargs.setdefault("dataset", str(dev_dataset))
        return G1ConfinedTrackEnv(testbed, **kwargs)

    return make
