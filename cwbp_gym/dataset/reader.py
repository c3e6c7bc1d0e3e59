"""Read-only access to dataset files: checks, migrations, plans into NumPy.

Every reader takes a registry name or a path (`resolve_dataset`) and a ``verify`` flag:

* ``None`` (default): check the file's sha256 whenever a digest is known (the registry
  entry's for a name, else the ``FILE.sha256`` sidecar); a plain file without one is read
  unchecked.
* ``True``: the same, and a file with no known digest is refused ("no checksum sidecar").
* ``False``: no sha256 at all, e.g. for very large files read often; HDF5's own chunk and
  metadata checksums still apply to whatever is read.

Hashing is cached per process (`checksum.verify_checksum`), so reading one file several
times hashes it once. Every fault of a file (missing, not HDF5, truncated, corrupt, wrong
schema, incomplete, checksum mismatch) raises one `DatasetError` that names the file and
the fault. No h5py handle outlives a call, so loaded objects pickle and cross process
boundaries.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cwbp_gym.dataset.checksum import verify_checksum
from cwbp_gym.dataset.format import (
    INDEX_DTYPE,
    index_row,
    meta_from_attrs,
    plan_from_raw,
    read_plan_raw,
)
from cwbp_gym.dataset.meta import SCHEMA_VERSION, DatasetMeta
from cwbp_gym.dataset.plan import Plan, check_plan
from cwbp_gym.dataset.registry import ResolvedDataset, resolve_dataset
from cwbp_gym.errors import DatasetError

__all__ = [
    "Migration",
    "iter_plans",
    "read_failures",
    "read_index",
    "read_meta",
    "read_plans",
    "register_migration",
]

#: What readers accept: a registry name, a path, or an already resolved source.
Source = str | os.PathLike[str] | ResolvedDataset


@dataclass(frozen=True)
class Migration:
    """Upgrade from schema `from_version` to `from_version + 1`, applied to raw reads."""

    from_version: int
    root: Callable[[dict[str, Any]], dict[str, Any]]  # root attributes -> upgraded
    plan: Callable[[dict[str, Any]], dict[str, Any]]  # raw plan (format.read_plan_raw) -> upgraded


_MIGRATIONS: dict[int, Migration] = {}


def register_migration(migration: Migration) -> None:
    """Teach the reader to open files of an older schema version."""
    _MIGRATIONS[migration.from_version] = migration


def _chain(path: Path, version: int) -> list[Migration]:
    if version > SCHEMA_VERSION:
        raise DatasetError(
            f"{path}: schema version {version} is newer than this cwbp reads "
            f"({SCHEMA_VERSION}); upgrade cwbp"
        )
    chain = []
    for v in range(version, SCHEMA_VERSION):
        if v not in _MIGRATIONS:
            raise DatasetError(
                f"{path}: schema version {version} is older than {SCHEMA_VERSION} "
                f"and no migration from version {v} is registered"
            )
        chain.append(_MIGRATIONS[v])
    return chain


@contextmanager
def _faults(path: Path, what: str) -> Iterator[None]:
    """Turn any low-level error inside the block into one DatasetError."""
    try:
        yield
    except DatasetError:
        raise
    except Exception as exc:  # h5py raises OSError, KeyError, ValueError, RuntimeError, ...
        text = str(exc) or type(exc).__name__
        kind = "truncated file" if "truncated" in text else "corrupt file"
        raise DatasetError(
            f"{path}: {kind}: {what} failed ({type(exc).__name__}: {text})"
        ) from None


@dataclass
class _Open:
    path: Path
    f: h5py.File
    attrs: dict[str, Any]
    meta: DatasetMeta
    migrations: list[Migration]


@contextmanager
def _open(source: Source, *, verify: bool | None) -> Iterator[_Open]:
    """Resolve, verify (``verify`` as in the module docstring), open and check a dataset."""
    resolved = resolve_dataset(source)
    path = resolved.path
    if not path.is_file():
        raise DatasetError(f"{path}: no such dataset file")
    if verify or (verify is None and resolved.sha256 is not None):
        verify_checksum(path, resolved.sha256)
    with _faults(path, "opening"):
        if not h5py.is_hdf5(path):
            raise DatasetError(f"{path}: not an HDF5 file")
        f = h5py.File(path, "r")
    try:
        with _faults(path, "reading root attributes"):
            attrs = {k: f.attrs[k] for k in f.attrs}
            if "schema_version" not in attrs:
                raise DatasetError(f"{path}: not a cwbp dataset (no schema_version attribute)")
            migrations = _chain(path, int(attrs["schema_version"]))
            if not bool(attrs.get("complete", False)):
                raise DatasetError(
                    f"{path}: incomplete file (no 'complete' attribute): its writer did not finish"
                )
            for m in migrations:
                attrs = m.root(attrs)
            meta = meta_from_attrs(attrs)
        yield _Open(path, f, attrs, meta, migrations)
    finally:
        f.close()


def _decode(index: np.ndarray) -> np.ndarray:
    dt = [
        (n, f"U{index.dtype[n].itemsize}")
        if index.dtype[n].kind == "S"
        else (n, index.dtype[n].base, index.dtype[n].shape)
        for n in index.dtype.names
    ]
    return index.astype(dt)


def _index(o: _Open) -> np.ndarray:
    path = o.path
    with _faults(path, "reading the index"):
        names = list(o.f["plans"].keys())
        if o.migrations:  # rebuild from the (migrated) plans themselves
            return _decode(np.array([index_row(_plan(o, n)) for n in names], INDEX_DTYPE))
        index = o.f["index"][()]
        if (
            index.dtype != INDEX_DTYPE
            or sorted(index["job_id"].astype(str)) != sorted(names)
            or len(names) != int(o.attrs.get("n_plans", -1))
        ):
            raise DatasetError(f"{path}: corrupt file: the index does not match the plans")
        return _decode(index)


def _plan(o: _Open, job_id: str) -> Plan:
    path = o.path
    with _faults(path, f"reading plan {job_id}"):
        g = o.f["plans"][job_id]
        if not bool(g.attrs.get("complete", False)):
            raise DatasetError(f"{path}: plan {job_id} is incomplete (no 'complete' attribute)")
        raw = read_plan_raw(g)
        for m in o.migrations:
            raw = m.plan(raw)
        plan = plan_from_raw(raw)
    if plan.job_id != job_id:
        raise DatasetError(f"{path}: corrupt file: group {job_id} holds plan {plan.job_id}")
    try:
        check_plan(plan, o.meta.layout)
    except DatasetError as exc:
        raise DatasetError(f"{path}: corrupt file: {exc}") from None
    return plan


def read_meta(source: Source, *, verify: bool | None = None) -> DatasetMeta:
    """The file's `DatasetMeta` after the full set of file-level checks."""
    with _open(source, verify=verify) as o:
        return o.meta


def read_index(source: Source, *, verify: bool | None = None) -> np.ndarray:
    """The plan index as a structured array (fields of format.INDEX_DTYPE, strings as str)."""
    with _open(source, verify=verify) as o:
        return _index(o)


def read_failures(source: Source, *, verify: bool | None = None) -> list[dict[str, Any]]:
    """Records of jobs that produced no plan (JSON dicts: job_id, kind, message, attempts...)."""
    with _open(source, verify=verify) as o, _faults(o.path, "reading failures"):
        return [json.loads(s) for s in o.f["failures"].asstr()[()]] if "failures" in o.f else []


def iter_plans(
    source: Source,
    job_ids: Iterable[str] | None = None,
    *,
    verify: bool | None = None,
) -> Iterator[Plan]:
    """Yield plans one at a time (all, or `job_ids` in that order); the file is open meanwhile."""
    with _open(source, verify=verify) as o:
        ids = list(_index(o)["job_id"]) if job_ids is None else list(job_ids)
        for job_id in ids:
            if job_id not in o.f["plans"]:
                raise DatasetError(f"{o.path}: no plan {job_id!r} in the file")
            yield _plan(o, job_id)


def read_plans(
    source: Source,
    *,
    testbed: str | None = None,
    sequence: str | None = None,
    feasible: bool | None = None,
    plan_kind: str | None = None,
    verify: bool | None = None,
) -> tuple[DatasetMeta, list[Plan]]:
    """Meta and the plans matching every given filter (None: no filter), in file order."""
    with _open(source, verify=verify) as o:
        index = _index(o)
        keep = np.ones(len(index), dtype=bool)
        for field, want in (
            ("testbed", testbed),
            ("sequence", sequence),
            ("feasible", feasible),
            ("plan_kind", plan_kind),
        ):
            if want is not None:
                keep &= index[field] == want
        return o.meta, [_plan(o, j) for j in index["job_id"][keep]]
