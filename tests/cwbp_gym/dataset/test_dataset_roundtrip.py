"""Write -> read gives back every field; selection, closest plan, pickling, docs coverage."""

from __future__ import annotations

import dataclasses
import pickle
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from cwbp_gym.dataset import (
    DatasetWriter,
    load_dataset,
    plans_equal,
    read_index,
    read_meta,
    write_dataset,
)
from cwbp_gym.dataset.synthetic import synthetic_plan
from cwbp_gym.errors import DatasetError

DOCS = Path(__file__).resolve().parents[3] / "docs" / "dataset.md"


def test_every_field_round_trips(dataset_file: Path, plans, make_meta) -> None:
    ds = load_dataset(dataset_file, feasible=None, verify=True)
    assert len(ds) == len(plans)
    for plan in plans:
        got = ds[plan.job_id]
        assert plans_equal(plan, got)
        for f in dataclasses.fields(plan):  # field by field, so a failure names the field
            a, b = getattr(plan, f.name), getattr(got, f.name)
            assert plans_equal(dataclasses.replace(plan, **{f.name: b}), plan), f.name
            del a
    meta = read_meta(dataset_file)
    want = make_meta()
    assert dataclasses.replace(meta, created="") == want
    assert meta.created.endswith("+00:00")


def test_kinematic_plan_without_torques_round_trips(tmp_path: Path, layout, make_meta) -> None:
    p = synthetic_plan(seed=7, layout=layout, duration=3.0, rate=10.0)
    kin = dataclasses.replace(p, plan_kind="kinematic-guide-ik", tau=None, contact_forces=None)
    path = write_dataset(tmp_path / "kin.h5", make_meta(), [kin])
    got = load_dataset(path, feasible=None)[0]
    assert got.tau is None and got.contact_forces is None and plans_equal(kin, got)
    with pytest.raises(DatasetError, match="needs tau"):
        write_dataset(tmp_path / "bad.h5", make_meta(), [dataclasses.replace(p, tau=None)])


def test_writer_rejects_plans_off_the_layout(tmp_path: Path, plans, make_meta) -> None:
    bad = dataclasses.replace(plans[0], q=plans[0].q[:, :-1])
    with (
        pytest.raises(DatasetError, match=r"q has shape"),
        DatasetWriter(tmp_path / "x.h5", make_meta()) as w,
    ):
        w.add(bad)
    assert list(tmp_path.iterdir()) == []  # the aborted temp file is gone, nothing published


def test_frame_reference_evaluates_through_its_end_points(plans) -> None:
    ref = plans[0].frame_refs["torso"]
    cp, ts = ref.control_points, ref.segment_times
    assert np.allclose(ref.evaluate(ts[:-1]), cp[:, 0])
    assert np.allclose(ref.evaluate(ts[-1]), cp[-1, -1])
    assert ref.evaluate(np.linspace(0, ts[-1], 7)).shape == (7, 3)


def test_selection_index_and_closest_plan(dataset_file: Path, plans) -> None:
    ds = load_dataset(dataset_file, feasible=None)
    index = read_index(dataset_file)
    assert sorted(index["job_id"]) == sorted(p.job_id for p in plans)
    hole = load_dataset(dataset_file, testbed="Hole", feasible=None)
    assert {p.testbed for p in hole} == {"Hole"} and len(hole) == 2
    assert len(ds.select(testbed="Hole", sequence="step_over")) == 2
    feas = load_dataset(dataset_file)  # default: feasible plans only
    assert all(p.feasibility.feasible for p in feas)
    assert len(feas) == sum(p.feasibility.feasible for p in plans)
    target = plans[2]
    assert ds.closest_plan(target.initial_base_xy + 0.01).job_id == target.job_id
    assert ds.closest_plan([10.0, 0.0], testbed="Hole").testbed == "Hole"
    with pytest.raises(DatasetError, match="no plan for testbed"):
        ds.closest_plan([0, 0], testbed="Nowhere")


def test_loaded_dataset_pickles_and_holds_no_handle(dataset_file: Path) -> None:
    ds = load_dataset(dataset_file, feasible=None)
    clone = pickle.loads(pickle.dumps(ds))
    assert all(plans_equal(a, b) for a, b in zip(ds, clone, strict=True))
    with h5py.File(dataset_file, "r+"):  # no reader still holds the file open
        pass


def test_docs_name_every_stored_field(dataset_file: Path) -> None:
    docs = DOCS.read_text()
    names: set[str] = set()
    with h5py.File(dataset_file, "r") as f:
        names.update(f.attrs)
        names.update(k for k in f if k != "plans")

        def visit(name: str, obj: h5py.HLObject) -> None:
            parts = name.split("/")[1:]  # drop "<job_id>"
            if parts and parts[0] not in ("contact_forces", "frame_refs"):
                names.add(parts[0])
            elif len(parts) == 3:
                names.add(parts[2])
            names.update(obj.attrs)

        f["plans"].visititems(visit)
        names.update(next(iter(f["plans"].values())).attrs)
    missing = sorted(n for n in names if not re.search(rf"[`/]{re.escape(n)}`", docs))
    assert not missing, f"docs/dataset.md does not document {missing}"


def test_existing_file_is_not_overwritten_by_default(dataset_file: Path, plans, make_meta) -> None:
    with pytest.raises(DatasetError, match="already exists"):
        write_dataset(dataset_file, make_meta(), plans)
    write_dataset(dataset_file, make_meta(), plans[:1], overwrite=True)
    assert len(read_index(dataset_file)) == 1


def test_a_plans_spec_is_its_job_spec_as_a_table(dataset_file: Path, plans) -> None:
    import json

    stored = load_dataset(dataset_file, feasible=None).plans[0]
    assert stored.spec == json.loads(stored.job_spec)
    # A plan made outside build-dataset may carry any string: no table, no error.
    for text in ("not json", "[1, 2]"):
        assert dataclasses.replace(plans[0], job_spec=text).spec == {}
    spec = {"testbed_hash": "ab", "planner_config": {"stage3": {"dt": 0.04}}}
    plan = dataclasses.replace(plans[0], job_spec=json.dumps(spec))
    assert plan.spec["planner_config"]["stage3"]["dt"] == 0.04
    assert pickle.loads(pickle.dumps(plan)).spec == spec
