"""`DatasetWriter`: the only way a dataset file comes into being.

Crash safety: the file is complete or absent. Plans are appended to a temp file in the
destination folder (``.NAME.XXXX.tmp``); `close` writes the index and the root `complete`
attribute last, fsyncs, `os.replace`s onto the destination, fsyncs the folder, then
writes the ``NAME.sha256`` sidecar the same way. A crash before `close` leaves the
destination untouched (the build driver keeps finished plans across crashes in its own
journal of one-plan files, see `cwbp_planner.build`). One process, the driver, writes.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from types import TracebackType

import h5py
import numpy as np

from cwbp_gym.dataset.checksum import fsync_dir, sha256_file, write_sidecar
from cwbp_gym.dataset.format import INDEX_DTYPE, index_row, write_meta, write_plan
from cwbp_gym.dataset.meta import DatasetMeta, utc_now
from cwbp_gym.dataset.plan import Plan, check_plan
from cwbp_gym.errors import DatasetError

__all__ = ["DatasetWriter", "write_dataset"]


class DatasetWriter:
    """Append plans, then `close()` to publish atomically (or leave the `with` block).

    >>> with DatasetWriter(path, meta) as w:
    ...     w.add(plan)
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        meta: DatasetMeta,
        *,
        overwrite: bool = False,
        sidecar: bool = True,
    ) -> None:
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise DatasetError(f"{self.path}: already exists (pass overwrite=True to replace it)")
        if not self.path.parent.is_dir():
            raise DatasetError(f"{self.path}: folder {self.path.parent} does not exist")
        self.meta = meta if meta.created else _stamped(meta)
        self._sidecar = sidecar
        self._rows: list[tuple] = []
        self._failures: list[str] = []
        fd, tmp = tempfile.mkstemp(
            dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".tmp"
        )
        os.close(fd)
        self._tmp = Path(tmp)
        # v110: superblock v3 + object header v2, whose metadata carry checksums too.
        self._h5: h5py.File | None = h5py.File(self._tmp, "w", libver=("v110", "v110"))
        write_meta(self._h5, self.meta)
        self._plans = self._h5.create_group("plans")

    @property
    def job_ids(self) -> set[str]:
        return {r[0].decode() for r in self._rows}

    def add(self, plan: Plan) -> None:
        """Validate `plan` against the file's layout and append it (flushed to the temp file)."""
        if self._h5 is None:
            raise DatasetError(f"{self.path}: writer is closed")
        check_plan(plan, self.meta.layout)
        if plan.job_id in self._plans:
            raise DatasetError(f"{self.path}: plan {plan.job_id} is already in the file")
        write_plan(self._plans, plan)
        self._rows.append(index_row(plan))
        self._h5.flush()

    def add_failure(self, record_json: str) -> None:
        """Record a job that produced no plan (JSON: job_id, job_spec, kind, message, attempts)."""
        self._failures.append(record_json)

    def close(self) -> Path:
        """Write the index (sorted by testbed, sequence, knee style, job id), failures and
        `complete`; publish atomically; write the sidecar."""
        if self._h5 is None:
            raise DatasetError(f"{self.path}: writer is already closed")
        try:
            f = self._h5
            index = np.array(self._rows, dtype=INDEX_DTYPE)
            index = index[
                np.argsort(
                    index, order=["testbed", "sequence", "knee_style", "job_id"], kind="stable"
                )
            ]
            f.create_dataset("index", data=index)
            f.create_dataset(
                "failures", data=np.array(self._failures, dtype=object), dtype=h5py.string_dtype()
            )
            f.attrs["n_plans"] = len(self._rows)
            f.attrs["complete"] = True
            f.close()
            self._h5 = None
            with open(self._tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            digest = sha256_file(self._tmp)
            os.replace(self._tmp, self.path)
            fsync_dir(self.path.parent)
        except BaseException:
            self.abort()
            raise
        if self._sidecar:
            write_sidecar(self.path, digest)
        return self.path

    def abort(self) -> None:
        """Drop the temp file; the destination is left as it was."""
        if self._h5 is not None:
            with contextlib.suppress(Exception):
                self._h5.close()
            self._h5 = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        if et is None:
            self.close()
        else:
            self.abort()


def _stamped(meta: DatasetMeta) -> DatasetMeta:
    from dataclasses import replace

    return replace(meta, created=utc_now())


def write_dataset(
    path: str | os.PathLike[str], meta: DatasetMeta, plans: list[Plan], *, overwrite: bool = False
) -> Path:
    """Write `plans` to a new dataset file at `path` in one go."""
    with DatasetWriter(path, meta, overwrite=overwrite) as w:
        for plan in plans:
            w.add(plan)
    return Path(path)
