"""The warm-started build a given build would be with more source plans per job: each of
its infeasible warm-started jobs is planned again with the ``--candidates`` closest
sources (`stage3.warm_start.solve_warm` tries them closest first until one ends
feasible), and the build's feasible plans are kept as they are, since their closest
source, tried first, already ended feasible and the current code stops there. Writes the
resulting dataset (the re-planned jobs have new job ids: their specs list the sources)
and prints each re-planned job's verdict and time [s]; then
``cwbp-planner benchmark --from-dataset OUT`` is its Table I row.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/retry_failures.py out/v13/warm_v12.h5 \\
        out/v13/retry2.h5 --candidates 2 --workers 2 [--fallback]
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

from cwbp_gym.dataset import Plan, iter_plans, read_failures, read_meta
from cwbp_gym.dataset.writer import DatasetWriter
from cwbp_planner.build.jobs import JobSpec, reassign_warm_start, stamp
from cwbp_planner.pipeline.job import run_job


def replan(job_spec: str, candidates: int, fallback: bool) -> tuple[Plan, float]:
    """The stored job ``job_spec`` with its sources re-assigned (``candidates`` closest
    in the same source dataset) and, with ``fallback``, the fallback to the two passes
    (else as the stored job had it), planned: the stamped plan and its wall time [s]."""
    spec = JobSpec.from_json(job_spec)
    new = reassign_warm_start(spec, candidates=candidates, warm_only=False if fallback else None)
    t0 = time.perf_counter()
    plan = run_job(new)
    return stamp(plan, new), time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("build", help="a warm-started build-dataset file")
    ap.add_argument("out", help="the dataset to write")
    ap.add_argument("--candidates", type=int, default=2, help="sources per re-planned job")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--fallback",
        action="store_true",
        help="plan a job its sources leave infeasible from scratch as well (the default of "
        "build-dataset --warm-start), also where the stored job was --warm-only",
    )
    a = ap.parse_args()
    plans = list(iter_plans(a.build))
    redo = [
        p for p in plans if not p.feasibility.feasible and JobSpec.from_json(p.job_spec).warm_start
    ]
    redo_ids = {p.job_id for p in redo}
    kept = [p for p in plans if p.job_id not in redo_ids]
    print(f"{a.build}: {len(plans)} plans, {len(redo)} infeasible warm-started to re-plan")
    new = []
    with ProcessPoolExecutor(a.workers) as pool:
        futures = [(p, pool.submit(replan, p.job_spec, a.candidates, a.fallback)) for p in redo]
        for old, fut in futures:
            plan, wall = fut.result()
            new.append(plan)
            verdict = "feasible" if plan.feasibility.feasible else plan.feasibility.reason
            print(
                f"{old.job_id} -> {plan.job_id} {old.sequence} "
                f"({old.total_solve_time:.0f} s before): {verdict}, {plan.total_solve_time:.0f} s "
                f"(wall {wall:.0f} s)",
                flush=True,
            )
    failures = read_failures(a.build)
    with DatasetWriter(a.out, read_meta(a.build)) as w:
        for plan in kept + new:
            w.add(plan)
        for rec in failures:  # jobs that failed before Stage 3 stay failures
            w.add_failure(json.dumps(rec, sort_keys=True))
    print(f"wrote {a.out}: {len(kept)} plans kept, {len(new)} re-planned, {len(failures)} failed")


if __name__ == "__main__":
    main()
