"""How datasets/cwbp-g1-v7.h5 was put together (run from the repository root).

Its Hole and ObstructedHole plans are the `build-dataset` journal of `out/v7/` (planned at
43ab742; the later planner commits leave those testbeds' plans unchanged: their joint
limits are the URDF's, and the rest are refactors with identical results). Its two
tilted-stairs plans there were planned with the URDF's ±15° ankle roll instead of the
testbed's ±36° (fixed in 92e3ace) and are left out; in their place come the stairs plans
planned at 92e3ace with 300-iteration QPs in every CSQP pass
(`--set stage3.max_qp_iters=300 --set stage3.max_qp_iters_pass2=300
--set stage3.polish_max_qp_iters=300`): one by `plan()` for the spawn (-0.0036, +0.0031)
(feasible) and those of `out/v7s/` (`build-dataset --testbeds TiltedStairs --trials 2`
with those settings). Every plan's job spec records the configuration it was planned with.

    .venv/bin/python docs/benchmark/v7_build/assemble_v7.py OUT.h5 V7.h5 STAIRS_PLAN.h5...
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import h5py

from cwbp_gym.dataset import DatasetWriter, iter_plans, read_failures, read_meta
from cwbp_gym.dataset.format import plan_from_raw, read_plan_raw


def stored_plans(path: Path):
    """Plans of a dataset file or of a build journal's part / `plan()` file (plans/<id>)."""
    try:
        read_meta(path)
    except Exception:  # a journal part or a scratch file: a bare plans group
        with h5py.File(path, "r") as h:
            group = h["plans"] if "plans" in h else h
            return [plan_from_raw(read_plan_raw(group[k])) for k in group]
    return list(iter_plans(path))


def main() -> None:
    out, v7, *stairs = (Path(a) for a in sys.argv[1:])
    meta = read_meta(v7)
    plans = [p for p in iter_plans(v7) if p.testbed != "TiltedStairs"]
    for path in stairs:
        plans += [p for p in stored_plans(path) if p.testbed == "TiltedStairs"]
    meta = dataclasses.replace(
        meta,
        name="cwbp-g1-v7",
        created="",
        extra={"assembled_by": "docs/benchmark/v7_build/assemble_v7.py"},
    )
    with DatasetWriter(out, meta) as w:
        seen = set()
        for p in plans:
            if p.spec_hash not in seen:
                seen.add(p.spec_hash)
                w.add(p)
        for rec in read_failures(v7):
            w.add_failure(json.dumps(rec, sort_keys=True))
    print(f"{out}: {len(seen)} plans")


if __name__ == "__main__":
    main()
