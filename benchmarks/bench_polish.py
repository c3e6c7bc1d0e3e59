"""The polish again, from where a build's infeasible plans ended: for each plan the
independent check rejects and `polish.wants_polish` takes, `polish.polish_plan` from its
stored trajectory under Stage-3 overrides, with each round's iterations, time and the
solve calls that accepted no step. Prints a table; ``--out`` keeps one JSON line per job
(a rerun skips the jobs already there).

    .venv/bin/python benchmarks/bench_polish.py datasets/cwbp-g1-v8.h5 --workers 2 \\
        --out out/polish/v8_default.jsonl
    .venv/bin/python benchmarks/bench_polish.py datasets/cwbp-g1-v8.h5 --set max_idle_calls=3

The stored plan of a failed job is the best of its collision pass and its polishes, so
this is the polish round a longer `polish_plan` would run next, from the same numbers
(float64 states and torques).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from cwbp_gym.dataset import iter_plans


def _parse_overrides(items: list[str]) -> dict[str, str]:
    """``--set NAME=VALUE`` items as {Stage3Config field: value text}."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: expected NAME=VALUE")
        out[key] = value
    return out


def polish_job(source: str, job_id: str, overrides: dict[str, str]) -> dict | None:
    """Re-polish one stored plan; None when it is feasible or not worth a polish."""
    from cwbp_gym.registry import load_sequence, load_testbed
    from cwbp_planner.build.jobs import override_config
    from cwbp_planner.pipeline import PipelineConfig, pipeline_config
    from cwbp_planner.pipeline.assemble import stage3_result
    from cwbp_planner.pipeline.baselines import build_guide
    from cwbp_planner.pipeline.plan import stage3_setup
    from cwbp_planner.stage3.polish import check_result, polish_plan, violation, wants_polish

    logging.basicConfig(level=logging.WARNING)
    plan = next(p for p in iter_plans(source) if p.job_id == job_id)
    seq = load_sequence(plan.sequence)
    tb = load_testbed(seq.testbed)
    # The overrides as build-dataset's --set applies them (JSON values, checked types).
    sets = [f"stage3.{k}={v}" for k, v in overrides.items()]
    full = pipeline_config("full", tb.name).to_dict()
    cfg = PipelineConfig.from_dict(override_config(full, sets))
    s3 = cfg.stage3
    base_xy = np.asarray(plan.initial_base_xy, float)
    guide = build_guide(tb, seq, base_xy, cfg)
    ctx, _, problem = stage3_setup(tb, seq, base_xy, cfg, guide)
    stored = stage3_result(plan)
    before = check_result(ctx, problem, stored, s3)
    if before.feasible or not wants_polish(before, s3):
        return None
    t0 = time.perf_counter()
    result, after = polish_plan(ctx, problem, s3, stored, before)
    elapsed = time.perf_counter() - t0
    rounds = {
        name: {
            "iterations": st.iterations,
            "time": st.solve_time,
            "idle_calls": st.idle_calls,
            "idle_time": st.idle_time,
            "calls": st.calls,
            "stopped_feasible": st.stopped_feasible,
            "rejected": st.rejected,
        }
        for name, st in result.passes.items()
    }
    return {
        "job_id": job_id,
        "sequence": plan.sequence,
        "build_time": plan.total_solve_time,
        "before": before.reason or "feasible",
        "violation_before": violation(before),
        "after": after.reason or "feasible",
        "violation_after": violation(after),
        "feasible": bool(after.feasible),
        "time": elapsed,
        "rounds": rounds,
        "overrides": overrides,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--set", action="append", default=[], help="Stage3Config NAME=JSON")
    ap.add_argument("--jobs", default="", help="comma-separated job ids (default: all)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, help="JSON lines, one per job (resumable)")
    args = ap.parse_args()
    overrides = _parse_overrides(args.set)
    wanted = {j for j in args.jobs.split(",") if j}
    plans = list(iter_plans(args.dataset))
    unknown = wanted - {p.job_id for p in plans}
    if unknown:
        raise SystemExit(f"--jobs: no plan {', '.join(sorted(unknown))} in {args.dataset}")
    jobs = [
        p.job_id for p in plans if not p.feasibility.feasible and (not wanted or p.job_id in wanted)
    ]
    rows = []
    if args.out and args.out.exists():
        rows = [json.loads(line) for line in args.out.read_text().splitlines() if line]
        seen = {r["job_id"] for r in rows}
        jobs = [j for j in jobs if j not in seen]
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(polish_job, str(args.dataset), j, overrides) for j in jobs]
        for fut in futures:
            row = fut.result()
            if row is None:
                continue
            rows.append(row)
            print(json.dumps(row), flush=True)
            if args.out:
                with args.out.open("a") as fh:
                    fh.write(json.dumps(row) + "\n")
    print(f"\noverrides: {overrides or 'none'}")
    print("| sequence | job | violation before | after | time [s] | rounds (iterations, "
          "s, idle calls, idle s) |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["sequence"], r["job_id"])):
        after = "feasible" if r["feasible"] else f"{r['violation_after']:.2f}"
        rounds = "; ".join(
            f"{k} {v['iterations']}, {v['time']:.0f}, {v['idle_calls']}, {v['idle_time']:.0f}"
            for k, v in r["rounds"].items()
        )
        print(
            f"| {r['sequence']} | {r['job_id']} | {r['violation_before']:.2f} | {after} | "
            f"{r['time']:.0f} | {rounds} |"
        )
    n = sum(r["feasible"] for r in rows)
    total = sum(r["time"] for r in rows)
    print(f"\n{n} of {len(rows)} feasible after the polish; {total:.0f} s in all")


if __name__ == "__main__":
    main()
