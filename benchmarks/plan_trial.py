"""Plan one `build-dataset` job, by sequence and trial, in this process, and print its
verdict, times and iterations as one JSON line: the job a build would run (the same
spawn, testbed settings and ``--set`` overrides, so the same job id), without a dataset.

    .venv/bin/python benchmarks/plan_trial.py hole_step_over 4 --set stage3.pass2_pull_out=false

Use it to re-plan the few jobs of a build that a change is about (two at once on the two
cores, as a two-worker build runs them).
"""

from __future__ import annotations

import argparse
import json
import time

from cwbp_gym.errors import CwbpError
from cwbp_planner.build.jobs import (
    DEFAULT_JOB_FN,
    describe_job_module,
    expand_jobs,
    job_configs,
    load_callable,
    registry_targets,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sequence", help="contact sequence, e.g. hole_step_over")
    ap.add_argument("trial", type=int, help="trial index (spawn position) of the build, from 0")
    ap.add_argument("--sample-seed", type=int, default=0, help="the build's sampling seed")
    ap.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="planner setting over the job's, as build-dataset --set",
    )  # fmt: skip
    ap.add_argument("--dry-run", action="store_true", help="print the job id and spawn only")
    args = ap.parse_args()
    try:
        run(args)
    except CwbpError as exc:
        raise SystemExit(f"plan_trial.py: {exc}") from None


def run(args: argparse.Namespace) -> None:
    if args.trial < 0:
        raise CwbpError(f"trial must be >= 0, got {args.trial}")
    targets = [t for t in registry_targets() if t.sequence == args.sequence]
    if not targets:
        names = sorted(t.sequence for t in registry_targets())
        raise CwbpError(f"unknown sequence {args.sequence!r}; valid: {names}")
    default, configs = job_configs(describe_job_module(DEFAULT_JOB_FN), targets, args.set)
    specs = expand_jobs(
        targets,
        trials=args.trial + 1,
        planner_config=default,
        sample_seed=args.sample_seed,
        testbed_configs=configs,
    )
    spec = next(s for s in specs if s.trial == args.trial)
    if args.dry_run:
        print(json.dumps({"job": spec.job_id, "spawn": list(spec.initial_base_xy)}))
        return
    t0 = time.perf_counter()
    plan = load_callable(DEFAULT_JOB_FN)(spec)
    f = plan.feasibility
    row = {
        "job": spec.job_id,
        "sequence": spec.sequence,
        "trial": spec.trial,
        "spawn": list(spec.initial_base_xy),
        "set": args.set,
        "feasible": bool(f.feasible),
        "reason": f.reason,
        "defect": f.dynamics_defect,
        "solve_times": {k: round(v, 1) for k, v in plan.solve_times.items()},
        "wall": round(time.perf_counter() - t0, 1),
        "iterations": {k: int(v) for k, v in plan.solver_iterations.items()},
    }
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
