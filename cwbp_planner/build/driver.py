"""`build-dataset`'s driver: runs job specs on an executor and journals every finished plan.

Crash safety: each finished plan is published at once as a one-plan dataset file
``OUT.parts/<job_id>.h5`` (temp file, fsync, `os.replace`, fsync folder), and each final
failure is appended to ``OUT.parts/failures.jsonl``. Whatever kills the driver (Ctrl-C,
SIGKILL, power loss), finished plans survive; ``resume=True`` skips their job ids and those
already in OUT. At the end (or on Ctrl-C) the journal and any earlier OUT are merged into
OUT atomically, and the journal is removed. The driver is the only process that writes.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

import cwbp_gym
from cwbp_gym.dataset import (
    DATASET_NAME_PATTERN,
    DatasetMeta,
    DatasetWriter,
    check_compatible,
    git_revision,
    merge_datasets,
    read_index,
    read_meta,
)
from cwbp_gym.errors import CwbpError, DatasetError, IncompatibleDatasets
from cwbp_planner.build.executors import Outcome, ProcessExecutor, RayExecutor, SerialExecutor
from cwbp_planner.build.jobs import JobSpec, PlannerDescription, Target, stamp

__all__ = ["BuildReport", "build_dataset", "build_meta", "dataset_name_for", "journal_dir"]

Executor = SerialExecutor | ProcessExecutor | RayExecutor


@dataclass(frozen=True)
class BuildReport:
    out: Path
    total: int  # job specs asked for
    skipped: int  # already done (in OUT or the journal)
    ok: int  # plans written this run (feasible or not)
    infeasible: int  # of which the planner judged infeasible
    failed: int  # jobs that ended without a plan
    retries: int  # crash/timeout resubmissions
    interrupted: bool
    n_plans: int  # plans in OUT after the build


def journal_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def dataset_name_for(out: Path) -> tuple[str, str | None]:
    """The dataset id for a build into ``out`` without ``--name``, and a note when it is not
    the file's stem: ``datasets/cwbp-g1-v1.h5`` -> ``cwbp-g1-v1``; ``narrow.h5`` ->
    ``narrow-v1`` (the stem, lower-cased, other characters as '-', then ``-v1``)."""
    if DATASET_NAME_PATTERN.match(out.stem):
        return out.stem, None
    base = re.sub(r"[^a-z0-9_-]+", "-", out.stem.lower()).strip("-_")
    name = f"{base}-v1"
    if not DATASET_NAME_PATTERN.match(name):
        raise CwbpError(
            f"cannot take a dataset name from {out.name!r}: name the file like "
            "'cwbp-g1-v1.h5' or pass --name NAME-v1"
        )
    return name, (
        f"{out.name!r} is not named like a dataset id (name-vN): the dataset is named "
        f"{name!r}; pass --name to choose another"
    )


def build_meta(desc: PlannerDescription, targets: Sequence[Target], name: str) -> DatasetMeta:
    """File metadata of a build: the planner's description plus the targets' hashes."""
    return DatasetMeta(
        name=name,
        layout=desc.layout,
        robot_model_hash=desc.robot_model_hash,
        planner_config=dict(desc.planner_config),
        testbed_hashes={t.testbed: t.testbed_hash for t in targets},
        sequence_hashes={f"{t.testbed}/{t.sequence}": t.sequence_hash for t in targets},
        package_version=cwbp_gym.__version__,
        git_revision=git_revision(),
        extra=_testbed_settings(desc, targets),
    )


def _testbed_settings(desc: PlannerDescription, targets: Sequence[Target]) -> dict:
    """The meta's record of the planned testbeds' own settings (each job spec holds its
    whole configuration; the meta's ``planner_config`` is the other testbeds')."""
    own = {
        t.testbed: dict(desc.testbed_settings[t.testbed])
        for t in targets
        if desc.testbed_settings.get(t.testbed)
    }
    return {"testbed_settings": own} if own else {}


def _scan_journal(parts: Path, meta: DatasetMeta) -> set[str]:
    """Job ids journalled so far; drops temp files and unreadable parts (re-run)."""
    done = set()
    for p in parts.iterdir():
        if p.name.startswith(".") and p.name.endswith(".tmp"):
            p.unlink()
        elif p.suffix == ".h5":
            try:
                check_compatible([("this build", meta), (str(p), read_meta(p))])
                done.add(p.stem)
            except IncompatibleDatasets as exc:
                raise CwbpError(
                    f"{parts} was made by another planner or robot model: "
                    f"{exc}; pass --overwrite to discard it"
                ) from None
            except DatasetError as exc:
                print(f"warning: dropping unreadable journal entry: {exc}", file=sys.stderr)
                p.unlink()
    return done


def _journal_failures(parts: Path) -> list[str]:
    path = parts / "failures.jsonl"
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            json.loads(line)
            out.append(line)
        except json.JSONDecodeError:  # a torn last line after a kill
            continue
    return out


def _append_failure(parts: Path, outcome: Outcome) -> None:
    record = {
        "job_id": outcome.spec.job_id,
        "job_spec": outcome.spec.to_json(),
        "kind": outcome.kind,
        "message": outcome.message,
        "attempts": outcome.attempts,
    }
    with open(parts / "failures.jsonl", "a") as fh:
        fh.write(json.dumps(record, sort_keys=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _prepare(
    out: Path, meta: DatasetMeta, *, resume: bool, overwrite: bool
) -> tuple[Path, set[str], bool]:
    parts = journal_dir(out)
    if not resume:
        if parts.exists() and not overwrite:
            raise CwbpError(
                f"{parts} holds plans of an unfinished build: pass --resume to "
                "continue it or --overwrite to discard it"
            )
        if out.exists() and not overwrite:
            raise CwbpError(
                f"{out} exists: pass --resume to add its missing plans or --overwrite to replace it"
            )
        if parts.exists():
            shutil.rmtree(parts)
    if not out.parent.is_dir():
        raise CwbpError(f"{out}: folder {out.parent} does not exist")
    parts.mkdir(exist_ok=True)
    done = _scan_journal(parts, meta)
    keep_out = resume and out.exists()
    if keep_out:
        old = read_meta(out)
        try:
            check_compatible([(str(out), old), ("this build", meta)])
        except DatasetError as exc:
            raise CwbpError(f"cannot resume into {out}: {exc}") from None
        done |= set(read_index(out)["job_id"])
    return parts, done, keep_out


def build_dataset(
    *,
    specs: Sequence[JobSpec],
    out: str | os.PathLike[str],
    job_fn: str,
    executor: Executor,
    meta: DatasetMeta,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> BuildReport:
    """Plan every spec not yet done, journal results, and assemble OUT (see module doc)."""
    out = Path(out)
    parts, done, keep_out = _prepare(out, meta, resume=resume, overwrite=overwrite)
    todo = [s for s in specs if s.job_id not in done]
    counts = {"ok": 0, "infeasible": 0, "failed": 0, "retries": 0}
    bar = tqdm(
        total=len(specs),
        initial=len(specs) - len(todo),
        unit="plan",
        desc=out.name,
        disable=not progress,
        dynamic_ncols=True,
    )
    interrupted = False
    events = executor.run(todo, job_fn)
    try:
        for o in events:
            _record(o, parts, meta, counts, bar)
    except KeyboardInterrupt:
        interrupted = True
        bar.write("interrupted: stopping workers; finished plans are kept")
    finally:
        events.close()
        bar.close()
    sources = ([out] if keep_out else []) + sorted(parts.glob("*.h5"))
    report = merge_datasets(
        sources,
        out,
        meta=meta,
        overwrite=True,
        record_sources=False,
        extra_failures=_journal_failures(parts),
    )
    shutil.rmtree(parts)
    return BuildReport(
        out=out,
        total=len(specs),
        skipped=len(specs) - len(todo),
        ok=counts["ok"],
        infeasible=counts["infeasible"],
        failed=counts["failed"],
        retries=counts["retries"],
        interrupted=interrupted,
        n_plans=report.n_plans,
    )


def _record(o: Outcome, parts: Path, meta: DatasetMeta, counts: dict[str, int], bar: tqdm) -> None:
    if not o.final:
        counts["retries"] += 1
        bar.write(
            f"job {o.spec.job_id} ({o.spec.testbed}/{o.spec.sequence}) {o.kind} on "
            f"attempt {o.attempts}: {o.message}; resubmitted"
        )
    elif o.plan is not None:
        plan = stamp(o.plan, o.spec)
        try:
            with DatasetWriter(
                parts / f"{plan.job_id}.h5", meta, overwrite=True, sidecar=False
            ) as w:
                w.add(plan)
        except DatasetError as exc:
            o = Outcome(o.spec, "error", o.attempts, message=str(exc))
        else:
            counts["ok"] += 1
            counts["infeasible"] += not plan.feasibility.feasible
    if o.final and o.plan is None:
        counts["failed"] += 1
        _append_failure(parts, o)
        bar.write(
            f"job {o.spec.job_id} ({o.spec.testbed}/{o.spec.sequence}) failed "
            f"[{o.kind}] after {o.attempts} attempt(s): {o.message}"
        )
    # The counts first, so that the update's refresh shows them with this job in them:
    # plans stored feasible, stored flagged infeasible, jobs that gave no plan.
    bar.set_postfix(
        feasible=counts["ok"] - counts["infeasible"],
        infeasible=counts["infeasible"],
        failed=counts["failed"],
        retries=counts["retries"],
        refresh=False,
    )
    if o.final:
        bar.update(1)
