"""Exports of a plan dataset to formats that neighbouring tools load: a Minari dataset
(offline RL, `minari.load_dataset`) and mjlab motion-tracking npz files (one per plan, for
``Mjlab-Tracking-Flat-Unitree-G1``). Every field of both is specified in ``docs/export.md``.

Typical use (what ``cwbp-planner export`` runs)::

    from cwbp_planner.export import export_dataset
    export_dataset("cwbp-g1-v4", "mjlab", Path("out/mjlab"), feasible_only=True)

An export is complete or absent. Every check (format, output path, optional dependency,
dataset integrity, a non-empty selection) runs before anything is written; the files are
then written into a hidden temp folder beside ``out`` and renamed to ``out`` at the end,
and a failure on the way removes the temp folder.

Needs only the core dependencies (MuJoCo for the forward kinematics of mjlab's body
fields), plus the ``minari`` extra for the Minari format; no network access.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import secrets
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cwbp_gym.dataset import (
    DatasetMeta,
    Plan,
    ResolvedDataset,
    iter_plans,
    read_index,
    read_meta,
    resolve_dataset,
)
from cwbp_gym.errors import CwbpError, DatasetError
from cwbp_gym.robot import g1

__all__ = ["FORMATS", "ExportError", "ExportReport", "Selection", "export_dataset", "locked_joints"]

#: Export format -> module with ``check_out(out)`` (raises before anything is written) and
#: ``write(selection, tmp, out, bar)`` (fills the temp folder ``tmp`` that becomes ``out``).
FORMATS: dict[str, str] = {
    "minari": "cwbp_planner.export.to_minari",
    "mjlab": "cwbp_planner.export.to_mjlab",
}


class ExportError(CwbpError):
    """An export request that cannot be served: unknown format, output path taken, an empty
    selection, a plan the format cannot hold (names what was wrong)."""


@dataclass(frozen=True, kw_only=True)
class Selection:
    """The plans an export writes: the source file, its metadata and the chosen job ids."""

    source: ResolvedDataset
    meta: DatasetMeta
    job_ids: tuple[str, ...]
    plan_kinds: tuple[str, ...]  # of each job id (`cwbp_gym.dataset.PLAN_KINDS`)
    feasible_only: bool

    def plans(self) -> Iterator[Plan]:
        """The selected plans, read one at a time in index order."""
        return iter_plans(self.source, self.job_ids)


@dataclass(frozen=True, kw_only=True)
class ExportReport:
    """What `export_dataset` wrote."""

    out: Path
    format: str
    n_plans: int  # plans written
    n_skipped: int  # plans of the file left out by the selection (infeasible ones)


def locked_joints(meta: DatasetMeta) -> tuple[str, ...]:
    """The G1 joints the dataset's robot model locks (the 29 minus its layout's joints).

    Raises `DatasetError` when the layout's joints are not this cwbp's G1 joints in tree
    order. (Whether the plans match this G1's kinematics is checked per plan where the
    kinematics are used: `cwbp_planner.export.to_mjlab.check_kinematics`.)
    """
    names = tuple(meta.layout.joint_names)
    locked = tuple(j for j in g1.JOINT_NAMES if j not in names)
    if names != g1.actuated_joints(locked) or meta.layout.nq != 7 + len(names):
        raise DatasetError(
            f"dataset {meta.name!r} is laid out for joints {list(names)} (nq {meta.layout.nq}),"
            f" not a subset of the G1's {list(g1.JOINT_NAMES)} in tree order with a free base"
        )
    return locked


def _select(source: str | os.PathLike[str], feasible_only: bool) -> tuple[Selection, int]:
    resolved = resolve_dataset(source)
    meta = read_meta(resolved)
    index = read_index(resolved)
    keep = index["feasible"].astype(bool) if feasible_only else np.ones(len(index), dtype=bool)
    ids = tuple(str(j) for j in index["job_id"][keep])
    kinds = tuple(str(k) for k in index["plan_kind"][keep])
    if not ids:
        what = f"no feasible plan (of {len(index)})" if feasible_only else "no plan"
        raise ExportError(f"{resolved.path}: nothing to export: the dataset has {what}")
    locked_joints(meta)
    sel = Selection(
        source=resolved, meta=meta, job_ids=ids, plan_kinds=kinds, feasible_only=feasible_only
    )
    return sel, len(index) - len(ids)


def export_dataset(
    source: str | os.PathLike[str],
    fmt: str,
    out: str | os.PathLike[str],
    *,
    feasible_only: bool = False,
    progress: bool = True,
) -> ExportReport:
    """Export the plans of ``source`` (a registry name or a path) as ``fmt`` to ``out``.

    ``fmt`` is a key of `FORMATS`; ``out`` must not exist (for Minari it is the dataset
    folder, its name the dataset's ``NAME-vN``; for mjlab a folder of npz files).
    ``feasible_only`` drops the plans flagged infeasible. Raises `ExportError` for a
    malformed request and `DatasetError` for a missing, corrupt or foreign dataset; in
    either case nothing is written.
    """
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}; valid: {', '.join(FORMATS)}")
    out = Path(out)
    if out.exists() or out.is_symlink():
        raise ExportError(f"{out} already exists; remove it or choose another --out")
    writer = importlib.import_module(FORMATS[fmt])
    writer.check_out(out)
    sel, skipped = _select(source, feasible_only)

    created = [d for d in (out.parent, *out.parent.parents) if not d.exists()]  # inner first
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.{os.getpid()}.{secrets.token_hex(4)}.partial"
    tmp.mkdir()
    try:
        with tqdm(
            total=len(sel.job_ids), desc=f"export {fmt}", unit="plan", disable=not progress
        ) as bar:
            writer.write(sel, tmp, out, bar)
        if out.exists():
            raise ExportError(f"{out} appeared during the export; the export is discarded")
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for d in created:
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    return ExportReport(out=out, format=fmt, n_plans=len(sel.job_ids), n_skipped=skipped)
