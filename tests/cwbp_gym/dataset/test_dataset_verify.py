"""The sha256 is verified whenever a digest is known: a dataset opened by registry name or by
a path with a ``.sha256`` sidecar fails on any flipped byte, even one inside a plan that the
load does not read; a path without a sidecar is read unchecked and claims no checksum."""

from __future__ import annotations

import shutil
from pathlib import Path

import gymnasium as gym
import h5py
import pytest

import cwbp_gym  # noqa: F401  (registers the env ids)
from cwbp_gym.dataset import checksum as checksum_mod
from cwbp_gym.dataset import load_dataset, read_index, read_meta, resolve_dataset, sha256_file
from cwbp_gym.dataset.checksum import sidecar_path
from cwbp_gym.envs.devdata import write_dev_dataset
from cwbp_gym.errors import DatasetError


def _registry(root: Path, name: str, file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A datasets.toml under ``root/registry`` publishing ``file`` as ``name``-v1."""
    (root / "registry").mkdir(exist_ok=True)
    reg = root / "registry" / "datasets.toml"
    reg.write_text(
        f'[[dataset]]\nname = "{name}"\nversion = 1\nsha256 = "{sha256_file(file)}"\n'
        f'size = {file.stat().st_size}\npath = "{file.relative_to(root)}"\n'
        'description = "test"\n'
    )
    monkeypatch.setenv("CWBP_DATASET_REGISTRY", str(reg))


def _chunk_offset(path: Path, testbed: str) -> int:
    """Byte offset of the middle of the first ``q`` chunk of a plan of ``testbed``."""
    job = next(j for j, tb in zip(*_ids_and_testbeds(path), strict=True) if tb == testbed)
    with h5py.File(path, "r") as f:
        info = f["plans"][job]["q"].id.get_chunk_info(0)
    return int(info.byte_offset + info.size // 2)


def _ids_and_testbeds(path: Path) -> tuple[list[str], list[str]]:
    index = read_index(path, verify=False)
    return list(index["job_id"]), list(index["testbed"])


def _offsets(path: Path, other_testbed: str) -> list[int]:
    """Superblock, a plan chunk of ``other_testbed``, the middle and the last byte."""
    size = path.stat().st_size
    return [0, _chunk_offset(path, other_testbed), size // 2, size - 1]


def _flipped(src: Path, offset: int, dst: Path, *, sidecar: bool) -> Path:
    """``src`` with byte ``offset`` inverted, written to ``dst`` (with ``src``'s sidecar
    renamed, when asked)."""
    data = bytearray(src.read_bytes())
    data[offset] ^= 0xFF
    dst.write_bytes(bytes(data))
    if sidecar:
        text = sidecar_path(src).read_text().replace(src.name, dst.name)
        sidecar_path(dst).write_text(text)
    return dst


def _expect_checksum_error(source: str | Path, file: Path, **kw) -> None:
    with pytest.raises(DatasetError) as info:
        load_dataset(source, feasible=None, **kw)
    assert str(file) in str(info.value) and "checksum" in str(info.value), str(info.value)


def test_registry_name_is_verified(tmp_path: Path, dataset_file: Path, monkeypatch) -> None:
    (tmp_path / "datasets").mkdir()
    good = tmp_path / "datasets" / "pub.h5"
    shutil.copyfile(dataset_file, good)  # no sidecar: the registry entry holds the digest
    _registry(tmp_path, "pub", good, monkeypatch)
    ds = load_dataset("pub", testbed="Hole", feasible=None)
    assert ds.sha256 == sha256_file(good) == resolve_dataset("pub-v1").sha256
    original = good.read_bytes()
    for off in _offsets(good, other_testbed="TiltedStairs"):
        _flipped(dataset_file, off, good, sidecar=False)
        _expect_checksum_error("pub", good, testbed="Hole")  # TiltedStairs byte: caught too
        _expect_checksum_error("pub-v1", good)
        with pytest.raises(DatasetError, match="checksum"):
            read_meta("pub")
        good.write_bytes(original)


def test_path_with_sidecar_is_verified(tmp_path: Path, dataset_file: Path) -> None:
    assert load_dataset(dataset_file).sha256 == sha256_file(dataset_file)
    for i, off in enumerate(_offsets(dataset_file, other_testbed="TiltedStairs")):
        bad = _flipped(dataset_file, off, tmp_path / f"flip_{i}.h5", sidecar=True)
        _expect_checksum_error(bad, bad, testbed="Hole")
        _expect_checksum_error(str(bad), bad)
        with pytest.raises(DatasetError, match="checksum"):
            read_index(bad)


def test_path_without_sidecar_claims_no_checksum(tmp_path: Path, dataset_file: Path) -> None:
    offsets = _offsets(dataset_file, other_testbed="TiltedStairs")
    for i, off in enumerate(offsets):
        bad = _flipped(dataset_file, off, tmp_path / f"bare_{i}.h5", sidecar=False)
        assert resolve_dataset(bad).sha256 is None
        try:
            ds = load_dataset(bad, testbed="Hole", feasible=None)
        except DatasetError as exc:  # HDF5's own checks may catch it: never as a sha256 fault
            assert "sha256" not in str(exc) and "checksum mismatch" not in str(exc)
        else:
            assert ds.sha256 is None
        if off == offsets[1]:  # inside a TiltedStairs plan: unread, so unnoticed
            assert len(load_dataset(bad, testbed="Hole", feasible=None)) > 0
        with pytest.raises(DatasetError, match="no checksum sidecar"):
            load_dataset(bad, verify=True)


def test_digest_is_cached_until_the_file_changes(dataset_file: Path, monkeypatch) -> None:
    calls = []
    real = checksum_mod.sha256_file
    monkeypatch.setattr(checksum_mod, "sha256_file", lambda p: calls.append(p) or real(p))
    monkeypatch.setattr(checksum_mod, "_DIGESTS", {})
    monkeypatch.setattr(checksum_mod, "_RACY_S", -1.0)  # cache files just written, too
    for _ in range(3):
        load_dataset(dataset_file, testbed="Hole")
    assert len(calls) == 1
    _flipped(dataset_file, dataset_file.stat().st_size // 2, dataset_file, sidecar=False)
    _expect_checksum_error(dataset_file, dataset_file)  # rewritten: hashed again
    assert len(calls) == 2


@pytest.fixture(scope="module")
def dev_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small G1 dataset of standing plans (Hole and TiltedStairs), with its sidecar."""
    path = tmp_path_factory.mktemp("verify") / "datasets" / "devver-v1.h5"
    path.parent.mkdir()
    return write_dev_dataset(path, testbeds=("Hole", "TiltedStairs"), duration=0.5)


@pytest.mark.parametrize("by", ["name", "path"])
def test_gym_make_verifies(dev_file: Path, tmp_path: Path, monkeypatch, by: str) -> None:
    env_id = "G1ConfinedTrack-Hole-v0"  # the flipped byte is in a TiltedStairs plan
    bad = tmp_path / "datasets" / dev_file.name
    bad.parent.mkdir()
    if by == "name":  # published with the intact file's digest, then corrupted
        shutil.copyfile(dev_file, bad)
        _registry(tmp_path, "devver", bad, monkeypatch)
    _flipped(dev_file, _chunk_offset(dev_file, "TiltedStairs"), bad, sidecar=by == "path")
    with pytest.raises(DatasetError) as info:
        gym.make(env_id, dataset="devver" if by == "name" else str(bad))
    assert str(bad) in str(info.value) and "checksum" in str(info.value)
    gym.make(env_id, dataset=str(dev_file)).close()  # the intact file makes an env
