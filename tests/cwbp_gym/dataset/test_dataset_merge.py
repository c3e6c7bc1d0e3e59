"""merge_datasets: de-duplication by spec hash, provenance, refused conflicts."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from cwbp_gym.dataset import merge_datasets, read_index, read_meta, write_dataset
from cwbp_gym.errors import DatasetError, IncompatibleDatasets


def test_merge_dedupes_and_unites(tmp_path: Path, make_meta, make_plans) -> None:
    a = write_dataset(tmp_path / "a.h5", make_meta("a-v1"), make_plans(3))
    meta_b = dataclasses.replace(
        make_meta("b-v1"), planner_config={"other": 1}, testbed_hashes={"Cave": "c" * 64}
    )
    b = write_dataset(tmp_path / "b.h5", meta_b, make_plans(3, offset=1))
    r = merge_datasets([a, b], tmp_path / "m.h5", name="m-v1")
    assert (r.n_plans, r.n_duplicates) == (4, 2)
    meta = read_meta(tmp_path / "m.h5", verify=True)
    assert meta.name == "m-v1" and set(meta.testbed_hashes) == {"Hole", "Cave"}
    assert meta.planner_config == {"merged": [{"phase_duration_s": 3.0}, {"other": 1}]}
    assert len(set(read_index(tmp_path / "m.h5")["job_id"])) == 4


def test_merge_refuses_conflicts(tmp_path: Path, make_meta, make_plans) -> None:
    a = write_dataset(tmp_path / "a.h5", make_meta("a-v1"), make_plans(1))
    b = write_dataset(tmp_path / "b.h5", make_meta("b-v1", robot_hash="robot-b"), make_plans(1))
    with pytest.raises(IncompatibleDatasets, match="conflicting robot model hashes"):
        merge_datasets([a, b], tmp_path / "m.h5")
    c_meta = dataclasses.replace(make_meta("c-v1"), testbed_hashes={"Hole": "f" * 64})
    c = write_dataset(tmp_path / "c.h5", c_meta, make_plans(1))
    with pytest.raises(IncompatibleDatasets, match="testbed 'Hole' has hash"):
        merge_datasets([a, c], tmp_path / "m.h5")
    assert issubclass(IncompatibleDatasets, DatasetError)
    assert not (tmp_path / "m.h5").exists() and len(list(tmp_path.iterdir())) == 6
