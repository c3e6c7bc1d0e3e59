"""Read-only access to dataset files: checks, migrations, plans into NumPy.

Every fault of a file (missing, not HDF5, truncated, corrupt, wrong schema, incomplete,
checksum mismatch) raises one `DatasetError` that names the file and the fault. No h5py
handle outlives a call, so loaded objects pickle and cross process boundaries.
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
    f: h5py.File
    attrs: dict[str, Any]
    meta: DatasetMeta
    migrations: list[Migration]


@contextmanager
def _open(source: str | os.PathLike[str], *, verify: bool | str = False) -> Iterator[_Open]:
    """Open and check a dataset; `verify` True checks the sidecar sha256, a str that digest."""
    path = Path(source)
    if not path.is_file():
        raise DatasetError(f"{path}: no such dataset file")
    if verify:
        verify_checksum(path, verify if isinstance(verify, str) else None)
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
        yield _Open(f, attrs, meta, migrations)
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


def _index(o: _Open, path: Path) -> np.ndarray:
    with _faults(path, "reading the index"):
        names = list(o.f["plans"].keys())
        if o.migrations:  # rebuild from the (migrated) plans themselves
            return _decode(np.array([index_row(_plan(o, path, n)) for n in names], INDEX_DTYPE))
        index = o.f["index"][()]
        if (
            index.dtype != INDEX_DTYPE
            or sorted(index["job_id"].astype(str)) != sorted(names)
            or len(names) != int(o.attrs.get("n_plans", -1))
        ):
            raise DatasetError(f"{path}: corrupt file: the index does not match the plans")
        return _decode(index)


def _plan(o: _Open, path: Path, job_id: str) -> Plan:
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


def read_meta(path: str | os.PathLike[str], *, verify: bool | str = False) -> DatasetMeta:
    """The file's `DatasetMeta` after the full set of file-level checks."""
    with _open(path, verify=verify) as o:
        return o.meta


def read_index(path: str | os.PathLike[str], *, verify: bool | str = False) -> np.ndarray:
    """The plan index as a structured array (fields of format.INDEX_DTYPE, strings as str)."""
    with _open(path, verify=verify) as o:
        return _index(o, Path(path))


def read_failures(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Records of jobs that produced no plan (JSON dicts: job_id, kind, message, attempts...)."""
    with _open(path) as o, _faults(Path(path), "reading failures"):
        return [json.loads(s) for s in o.f["failures"].asstr()[()]] if "failures" in o.f else []


def iter_plans(
    path: str | os.PathLike[str],
    job_ids: Iterable[str] | None = None,
    *,
    verify: bool | str = False,
) -> Iterator[Plan]:
    """Yield plans one at a time (all, or `job_ids` in that order); the file is open meanwhile."""
    p = Path(path)
    with _open(p, verify=verify) as o:
        ids = list(_index(o, p)["job_id"]) if job_ids is None else list(job_ids)
        for job_id in ids:
            if job_id not in o.f["plans"]:
                raise DatasetError(f"{p}: no plan {job_id!r} in the file")
            yield _plan(o, p, job_id)


def read_plans(
    path: str | os.PathLike[str],
    *,
    testbed: str | None = None,
    sequence: str | None = None,
    feasible: bool | None = None,
    plan_kind: str | None = None,
    verify: bool | str = False,
) -> tuple[DatasetMeta, list[Plan]]:
    """Meta and the plans matching every given filter (None: no filter), in file order."""
    p = Path(path)
    with _open(p, verify=verify) as o:
        index = _index(o, p)
        keep = np.ones(len(index), dtype=bool)
        for field, want in (
            ("testbed", testbed),
            ("sequence", sequence),
            ("feasible", feasible),
            ("plan_kind", plan_kind),
        ):
            if want is not None:
                keep &= index[field] == want
        return o.meta, [_plan(o, p, j) for j in index["job_id"][keep]]
