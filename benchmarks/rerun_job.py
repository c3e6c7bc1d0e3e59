"""Plan one stored job again from its job spec (the same planner configuration, spawn and
warm start) and print its verdict, stage times [s] and iterations beside the stored
plan's: what a profile of one job runs.

    .venv/bin/python benchmarks/rerun_job.py DATASET JOB_ID [--source-rank R]
    py-spy record --native -r 20 --format raw -o prof.txt -- \\
        .venv/bin/python benchmarks/rerun_job.py DATASET JOB_ID [--source-rank R]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from cwbp_gym.dataset import iter_plans
from cwbp_planner.build.jobs import JobSpec, reassign_warm_start, split_warm_start, warm_start_ref
from cwbp_planner.pipeline.job import run_job


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", help="registry name or path of the dataset holding the job")
    ap.add_argument("job_id", help="the job's id (16 hex digits)")
    ap.add_argument(
        "--source-rank",
        type=int,
        default=None,
        metavar="R",
        help="a warm-started job: start from its R-th closest source alone (0: the closest)",
    )
    a = ap.parse_args()
    stored = next(iter_plans(a.dataset, [a.job_id]))
    spec = JobSpec.from_json(stored.job_spec)
    if a.source_rank is not None:
        ranked = reassign_warm_start(spec, candidates=a.source_rank + 1)
        dataset, ids = split_warm_start(ranked.warm_start)
        spec = dataclasses.replace(spec, warm_start=warm_start_ref(dataset, ids[a.source_rank]))
    t0 = time.perf_counter()
    plan = run_job(spec)
    wall = time.perf_counter() - t0
    print("| | verdict | stage times [s] | iterations |")
    print("|---|---|---|---|")
    for name, p, extra in (("stored", stored, ""), ("now", plan, f" (wall {wall:.0f} s)")):
        times = ", ".join(f"{k} {v:.1f}" for k, v in p.solve_times.items())
        iters = ", ".join(f"{k} {v}" for k, v in p.solver_iterations.items())
        verdict = "feasible" if p.feasibility.feasible else p.feasibility.reason
        print(f"| {name} | {verdict} | {times}{extra} | {iters} |")


if __name__ == "__main__":
    main()
