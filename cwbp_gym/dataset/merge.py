"""Combine dataset files into one: team merges (`cwbp-planner merge`) and the build driver's
final assembly of its journal. Plans are de-duplicated by job-spec hash (first source wins)."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from cwbp_gym.dataset.checksum import sha256_file
from cwbp_gym.dataset.meta import DatasetMeta
from cwbp_gym.dataset.reader import iter_plans, read_failures, read_index, read_meta
from cwbp_gym.dataset.writer import DatasetWriter
from cwbp_gym.errors import DatasetError, IncompatibleDatasets

__all__ = ["MergeReport", "check_compatible", "merge_datasets"]


@dataclass(frozen=True)
class MergeReport:
    path: Path
    n_plans: int
    n_duplicates: int  # plans dropped because an earlier source had the same spec hash
    n_failures: int


def _union(label: str, maps: Sequence[tuple[str, dict[str, str]]]) -> dict[str, str]:
    out: dict[str, str] = {}
    owner: dict[str, str] = {}
    for src, m in maps:
        for k, v in m.items():
            if k in out and out[k] != v:
                raise IncompatibleDatasets(
                    f"cannot merge: {label} {k!r} has hash {out[k][:12]} in "
                    f"{owner[k]} but {v[:12]} in {src}"
                )
            out[k], owner[k] = v, src
    return out


def check_compatible(metas: Sequence[tuple[str, DatasetMeta]]) -> None:
    """Refuse files made with different robot models or layouts: `IncompatibleDatasets`
    naming both sources (labels paired with each meta)."""
    src0, m0 = metas[0]
    for src, m in metas[1:]:
        if m.robot_model_hash != m0.robot_model_hash:
            raise IncompatibleDatasets(
                f"cannot merge: conflicting robot model hashes ({src0}: {m0.robot_model_hash}, "
                f"{src}: {m.robot_model_hash}); plans of different robot models cannot share "
                "a file"
            )
        if m.layout != m0.layout:
            raise IncompatibleDatasets(
                f"cannot merge: {src0} and {src} lay out the robot differently"
            )


def merge_datasets(
    sources: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    meta: DatasetMeta | None = None,
    name: str | None = None,
    verify: bool | None = None,
    overwrite: bool = False,
    record_sources: bool = True,
    extra_failures: Sequence[str] = (),
) -> MergeReport:
    """Write the union of `sources` to `out` (atomically, with sidecar).

    `meta` (default: the first source's, renamed to `name`) gives the result's metadata;
    testbed/sequence hashes are united (a name with two hashes is refused) and differing
    planner configs are kept side by side under ``{"merged": [...]}``. Sources are read
    with `verify` (see `cwbp_gym.dataset.reader`: by default each source's sha256 is
    checked whenever a digest is known). `IncompatibleDatasets` when sources cannot share
    a file.
    """
    paths = [Path(s) for s in sources]
    if not paths and meta is None:
        raise DatasetError("merge needs at least one source file")
    metas = [(str(p), read_meta(p, verify=verify)) for p in paths]
    if meta is not None:
        metas.insert(0, ("the new file", meta))
    check_compatible(metas)
    base = meta or metas[0][1]
    configs = []
    for _, m in metas:
        if m.planner_config not in configs:
            configs.append(m.planner_config)
    extra = dict(base.extra)
    if record_sources:
        extra["merged_from"] = [
            {"file": p.name, "name": m.name, "sha256": sha256_file(p)}
            for p, (_, m) in zip(paths, metas[len(metas) - len(paths) :], strict=True)
        ]
    merged = replace(
        base,
        name=name or base.name,
        created="",
        extra=extra,
        planner_config=configs[0] if len(configs) == 1 else {"merged": configs},
        testbed_hashes=_union("testbed", [(s, dict(m.testbed_hashes)) for s, m in metas]),
        sequence_hashes=_union("sequence", [(s, dict(m.sequence_hashes)) for s, m in metas]),
    )
    seen: set[str] = set()
    dups = 0
    failures: dict[str, str] = {}
    with DatasetWriter(out, merged, overwrite=overwrite) as w:
        for p in paths:
            index = read_index(p, verify=verify)
            take = [j for j in index["job_id"] if j not in w.job_ids]
            dups += len(index) - len(take)
            for plan in iter_plans(p, take, verify=verify):
                if plan.spec_hash in seen:
                    dups += 1
                    continue
                seen.add(plan.spec_hash)
                w.add(plan)
            for rec in read_failures(p, verify=verify):
                failures[rec["job_id"]] = json.dumps(rec, sort_keys=True)
        for text in extra_failures:
            failures[json.loads(text)["job_id"]] = text
        done = w.job_ids
        kept = [f for j, f in sorted(failures.items()) if j not in done]
        for text in kept:
            w.add_failure(text)
    return MergeReport(Path(out), len(done), dups, len(kept))
