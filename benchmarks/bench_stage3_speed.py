"""Stage-3 speed: one full plan per (sequence, spawn) and Stage-3 setting, in one
process, one plan at a time. Each setting is the sequence's shipped configuration
(`pipeline_config("full", testbed)`, the testbed's own settings included) with a few
Stage-3 fields changed: "shipped" (none), "before" (no feasibility stop: the settings of
the first Table I run), "feasible-stop" (CSQP pass 1 and the feasibility stop, no early
stop), "stops" (the early stop every 10 iterations too), "fddp" (FDDP pass 1 with limit
barriers, and the early stop), "fddp-csqp" (``fddp_iters`` FDDP iterations, then CSQP
pass 1), "joint-rows" (joint-position limit rows only),
"no-rollout" (no closed-loop rollout in the feasibility stop) and "no-closure" (no gap
closure in it). Prints one markdown table: the verdict, wall time [s] per stage, each
run's time as a ratio of the first setting's run of the same plan, the iterations per
pass, and the process's peak resident memory so far [GB].

    .venv/bin/python benchmarks/bench_stage3_speed.py [--sequences hole_step_over ...]
        [--spawns 0,0 0.02,-0.03] [--configs before,feasible-stop,stops,fddp,fddp-csqp,joint-rows,
        no-rollout,no-closure,shipped]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import platform
import resource
import time

from cwbp_planner.pipeline import pipeline_config, plan

#: Each setting's changes to the shipped Stage-3 fields of the sequence's testbed.
CONFIGS: dict[str, dict[str, object]] = {
    "shipped": {},
    "before": {"pass1_solver": "csqp", "early_stop_every": 0, "feasibility_check_every": 0},
    "feasible-stop": {"pass1_solver": "csqp", "early_stop_every": 0, "feasibility_check_every": 5},
    "stops": {"pass1_solver": "csqp", "early_stop_every": 10, "feasibility_check_every": 5},
    "fddp": {"pass1_solver": "fddp", "early_stop_every": 10, "feasibility_check_every": 5},
    "fddp-csqp": {"pass1_solver": "fddp-csqp"},
    "joint-rows": {"limit_rows": "joints"},
    "no-rollout": {"rollout_gap": 0.0},
    "no-closure": {"closure_gap": 0.0},
}


def _row(name: str, sequence: str, xy, seconds: float, result, base: float | None) -> str:
    p = result.plan
    iters = {k.removeprefix("stage3_"): v for k, v in p.solver_iterations.items() if "stage3" in k}
    stage3 = p.solve_times.get("stage3", float("nan"))
    guide = sum(v for k, v in p.solve_times.items() if k != "stage3")
    verdict = "feasible" if p.feasibility.feasible else p.feasibility.reason[:40]
    ratio = f"{seconds / base:.2f}" if base else "1.00"
    its = ", ".join(f"{k} {v}" for k, v in iters.items())
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB
    return (
        f"| {sequence} | ({xy[0]:+.3f}, {xy[1]:+.3f}) | {name} | {verdict} | {seconds:.0f} | "
        f"{guide:.1f} | {stage3:.0f} | {ratio} | {its} | {peak:.1f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", nargs="+", default=["hole_step_over"])
    ap.add_argument("--spawns", nargs="+", default=["0,0"], help="x,y [m] offsets")
    ap.add_argument("--configs", default="before,feasible-stop")
    args = ap.parse_args()
    names = args.configs.split(",")
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        ap.error(f"unknown --configs {unknown}; valid: {sorted(CONFIGS)}")
    print(f"{platform.node()}, {os.cpu_count()} CPUs, one plan at a time\n")
    print("| sequence | spawn [m] | Stage 3 | verdict | total [s] | guide [s] | stage 3 [s] "
          "| ratio | iterations | peak RSS [GB] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for sequence in args.sequences:
        testbed = _testbed(sequence)
        shipped = pipeline_config("full", testbed)
        for spawn in args.spawns:
            xy = tuple(float(v) for v in spawn.split(","))
            base = None
            for name in names:
                stage3 = dataclasses.replace(shipped.stage3, **CONFIGS[name])
                cfg = dataclasses.replace(shipped, stage3=stage3)
                t0 = time.perf_counter()
                result = plan(testbed, sequence, xy, None, cfg)
                seconds = time.perf_counter() - t0
                print(_row(name, sequence, xy, seconds, result, base), flush=True)
                base = seconds if base is None else base
                gc.collect()


def _testbed(sequence: str) -> str:
    from cwbp_gym.registry import load_sequence

    return load_sequence(sequence).testbed


if __name__ == "__main__":
    main()
