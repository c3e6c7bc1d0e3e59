"""Published datasets: names resolve through datasets.toml, sha256 is checked, downloads
are cached atomically; local paths work wherever names do."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from cwbp_gym.dataset import ResolvedDataset, load_dataset, resolve_dataset, sha256_file
from cwbp_gym.dataset.registry import load_registry
from cwbp_gym.errors import DatasetError, RegistryError


def _registry(root: Path, body: str) -> Path:
    (root / "registry").mkdir(exist_ok=True)
    path = root / "registry" / "datasets.toml"
    path.write_text(body)
    return path


def _entry(
    name: str,
    version: int,
    file: Path,
    *,
    key: str,
    value: str,
    sha: str | None = None,
    size: int | None = None,
) -> str:
    return (
        f'[[dataset]]\nname = "{name}"\nversion = {version}\n'
        f'sha256 = "{sha or sha256_file(file)}"\nsize = {size or file.stat().st_size}\n'
        f'{key} = "{value}"\ndescription = "test"\n'
    )


@pytest.fixture
def cache(tmp_path: Path, monkeypatch) -> Path:
    monkeypatch.setenv("CWBP_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_local_entry_by_id_and_latest_name(tmp_path: Path, dataset_file: Path, monkeypatch) -> None:
    (tmp_path / "datasets").mkdir()
    shipped = tmp_path / "datasets" / "demo-v2.h5"
    shutil.copyfile(dataset_file, shipped)
    reg = _registry(
        tmp_path,
        _entry("demo", 1, shipped, key="path", value="datasets/x.h5")
        + _entry("demo", 2, shipped, key="path", value="datasets/demo-v2.h5"),
    )
    monkeypatch.setenv("CWBP_DATASET_REGISTRY", str(reg))
    assert resolve_dataset("demo") == ResolvedDataset(shipped, sha256_file(shipped), "demo-v2")
    assert resolve_dataset("demo-v2").path == shipped
    assert len(load_dataset("demo", feasible=None)) == 4
    digest = sha256_file(dataset_file)  # a path is a path; its sidecar gives the digest
    assert resolve_dataset(str(dataset_file)) == ResolvedDataset(dataset_file, digest)
    with pytest.raises(DatasetError, match=r"published: \['demo-v1', 'demo-v2'\]"):
        resolve_dataset("nothing")
    with pytest.raises(DatasetError, match="not present and has no URL"):
        resolve_dataset("demo-v1")
    shipped.write_bytes(shipped.read_bytes()[:-1] + b"\0")  # tampered shipped file
    with pytest.raises(DatasetError, match="checksum mismatch"):
        load_dataset("demo-v2")


def test_download_is_verified_and_cached(
    tmp_path: Path, dataset_file: Path, cache: Path, monkeypatch
) -> None:
    url = dataset_file.as_uri()
    reg = _registry(tmp_path, _entry("remote", 1, dataset_file, key="url", value=url))
    monkeypatch.setenv("CWBP_DATASET_REGISTRY", str(reg))
    path, digest, _ = dataclasses.astuple(resolve_dataset("remote-v1"))
    assert path == cache / "datasets" / "remote-v1.h5" and sha256_file(path) == digest
    dataset_file.unlink()  # second use comes from the cache
    assert len(load_dataset("remote", feasible=None)) == 4


def test_bad_downloads_leave_nothing_behind(
    tmp_path: Path, dataset_file: Path, cache: Path, monkeypatch
) -> None:
    url = dataset_file.as_uri()
    reg = _registry(
        tmp_path,
        _entry("bad", 1, dataset_file, key="url", value=url, sha="0" * 64)
        + _entry("gone", 1, dataset_file, key="url", value=url + ".missing"),
    )
    monkeypatch.setenv("CWBP_DATASET_REGISTRY", str(reg))
    with pytest.raises(DatasetError, match="does not match the registry"):
        resolve_dataset("bad")
    with pytest.raises(DatasetError, match="download of gone-v1 failed"):
        resolve_dataset("gone")
    assert list((cache / "datasets").iterdir()) == []


@pytest.mark.parametrize(
    "body, fault",
    [
        ("[[dataset]\n", "invalid TOML"),
        ('[[dataset]]\nname = "x"\n', "missing"),
        (
            '[[dataset]]\nname="x"\nversion=1\nsha256="12"\nsize=1\npath="a"\ndescription=""\n',
            "64 hex",
        ),
    ],
)
def test_malformed_registry(tmp_path: Path, body: str, fault: str) -> None:
    reg = _registry(tmp_path, body)
    with pytest.raises(RegistryError, match=fault) as info:
        load_registry(reg)
    assert str(reg) in str(info.value)


def test_shipped_registry_parses() -> None:
    load_registry()
