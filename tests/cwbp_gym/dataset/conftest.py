"""Shared fixtures: a small synthetic dataset (short plans keep the suite fast)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cwbp_gym.dataset import DatasetMeta, Plan, write_dataset
from cwbp_gym.dataset.synthetic import synthetic_layout, synthetic_plan

LAYOUT = synthetic_layout()


def make_meta(name: str = "unit-test-v1", robot_hash: str = "robot-a") -> DatasetMeta:
    return DatasetMeta(
        name=name,
        layout=LAYOUT,
        robot_model_hash=robot_hash,
        planner_config={"phase_duration_s": 3.0},
        testbed_hashes={"Hole": "a" * 64},
        sequence_hashes={"Hole/step_over": "b" * 64},
        package_version="0.1.0",
        git_revision="deadbeef",
    )


def make_plans(n: int = 4, duration: float = 6.0, offset: int = 0) -> list[Plan]:
    return [
        synthetic_plan(
            seed=offset + i,
            layout=LAYOUT,
            duration=duration,
            rate=25.0,
            testbed="Hole" if i % 2 else "TiltedStairs",
            sequence="step_over" if i % 2 else "opposing",
            initial_base_xy=(-1.0 + 0.1 * i, 0.05 * i),
        )
        for i in range(n)
    ]


@pytest.fixture
def layout():
    return LAYOUT


@pytest.fixture(name="make_meta")
def make_meta_fixture():
    """Factory: make_meta(name=..., robot_hash=...) -> DatasetMeta."""
    return make_meta


@pytest.fixture(name="make_plans")
def make_plans_fixture():
    """Factory: make_plans(n, duration, offset) -> list[Plan]."""
    return make_plans


@pytest.fixture
def plans() -> list[Plan]:
    return make_plans()


@pytest.fixture
def dataset_file(tmp_path: Path, plans: list[Plan]) -> Path:
    return write_dataset(tmp_path / "ds.h5", make_meta(), plans)
