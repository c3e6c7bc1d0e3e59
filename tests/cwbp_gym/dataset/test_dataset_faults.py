"""Every bad file raises one DatasetError that names the file and the fault."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from cwbp_gym.dataset import Migration, load_dataset, plans_equal, read_meta
from cwbp_gym.dataset import reader as reader_mod
from cwbp_gym.dataset.checksum import sidecar_path
from cwbp_gym.errors import DatasetError


def fault(path: Path, match: str, **kw) -> DatasetError:
    """Load `path`, expect one DatasetError naming it and matching `match`."""
    with pytest.raises(DatasetError) as info:
        load_dataset(path, feasible=None, **kw)
    err = info.value
    assert str(path) in str(err) and err.__cause__ is None
    assert err.__context__ is None or err.__suppress_context__  # no h5py traceback chained
    assert match in str(err), str(err)
    return err


def copy(src: Path, name: str) -> Path:
    """A copy of `src` without its sidecar: the edits below are then caught by the reader's
    structural checks, not by the sha256 (which would catch any edit first)."""
    dst = src.with_name(name)
    shutil.copyfile(src, dst)
    return dst


def test_missing_file(tmp_path: Path) -> None:
    fault(tmp_path / "absent.h5", "no such dataset file")


def test_not_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "notes.h5"
    path.write_text("this is not HDF5\n" * 100)
    fault(path, "not an HDF5 file")


def test_truncated_at_random_offsets(dataset_file: Path) -> None:
    data = dataset_file.read_bytes()
    rng = np.random.default_rng(0)
    offsets = [0, 8, 100, len(data) - 1, *rng.integers(1, len(data) - 1, 12)]
    for off in offsets:
        path = dataset_file.with_name(f"trunc_{off}.h5")
        path.write_bytes(data[:off])
        assert len(fault(path, "").args) == 1
        with pytest.raises(DatasetError, match=r"truncated|not an HDF5 file"):
            read_meta(path)


def test_flipped_byte(dataset_file: Path, plans) -> None:
    data = dataset_file.read_bytes()
    sidecar = sidecar_path(dataset_file).read_text()
    rng = np.random.default_rng(1)
    originals = {p.job_id: p for p in plans}
    silently_harmless = 0
    for i, off in enumerate(rng.integers(0, len(data), 24)):
        flipped = bytearray(data)
        flipped[off] ^= 0xFF
        path = dataset_file.with_name(f"flip_{i}.h5")
        path.write_bytes(bytes(flipped))
        sidecar_path(path).write_text(sidecar.replace(dataset_file.name, path.name))
        fault(path, "checksum mismatch")
        try:  # without the sha256: HDF5/Fletcher-32 checksums catch it, or the data is intact
            ds = load_dataset(path, feasible=None, verify=False)
        except DatasetError as exc:
            assert str(path) in str(exc)
        else:
            assert all(plans_equal(originals[p.job_id], p) for p in ds)
            silently_harmless += 1
    assert silently_harmless < 24


def test_wrong_schema_version(dataset_file: Path, monkeypatch) -> None:
    newer = copy(dataset_file, "newer.h5")
    with h5py.File(newer, "r+") as f:
        f.attrs["schema_version"] = 99
    fault(newer, "schema version 99 is newer")
    older = copy(dataset_file, "older.h5")
    with h5py.File(older, "r+") as f:
        f.attrs["schema_version"] = 0
        f.attrs["old_name"] = f.attrs["name"]
        del f.attrs["name"]
    fault(older, "no migration from version 0")
    monkeypatch.setattr(reader_mod, "_MIGRATIONS", {})

    def root(attrs: dict) -> dict:
        return {**attrs, "name": attrs["old_name"], "schema_version": 1}

    reader_mod.register_migration(Migration(from_version=0, root=root, plan=lambda raw: raw))
    assert len(load_dataset(older, feasible=None)) == 4  # the hook upgrades old files


def test_missing_complete_flag(dataset_file: Path) -> None:
    path = copy(dataset_file, "incomplete.h5")
    with h5py.File(path, "r+") as f:
        del f.attrs["complete"]
    fault(path, "incomplete file")
    path = copy(dataset_file, "plan_incomplete.h5")
    with h5py.File(path, "r+") as f:
        del next(iter(f["plans"].values())).attrs["complete"]
    fault(path, "is incomplete")


def test_checksum_mismatch_and_missing_sidecar(dataset_file: Path) -> None:
    side = sidecar_path(dataset_file)
    side.write_text("0" * 64 + f"  {dataset_file.name}\n")
    fault(dataset_file, "checksum mismatch")  # a sidecar is checked by default
    fault(dataset_file, "checksum mismatch", verify=True)
    assert len(load_dataset(dataset_file, feasible=None, verify=False)) == 4  # opted out
    side.write_text("garbage\n")
    fault(dataset_file, "malformed", verify=True)
    side.unlink()
    fault(dataset_file, "no checksum sidecar", verify=True)
    assert len(load_dataset(dataset_file, feasible=None)) == 4  # no digest known: loads


def test_index_that_disagrees_with_plans(dataset_file: Path) -> None:
    path = copy(dataset_file, "badindex.h5")
    with h5py.File(path, "r+") as f:
        del f["plans"][next(iter(f["plans"]))]
    fault(path, "index does not match")
