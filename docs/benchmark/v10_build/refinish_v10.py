"""Finish a build's plans with the gap closure Stage 3 now ends with (run from the
repository root).

    .venv/bin/python docs/benchmark/v10_build/refinish_v10.py OUT.h5 IN.h5 [IN.h5 ...] \
        [FAILURES.jsonl] [--name cwbp-g1-v10]

`pipeline.plan` runs Stages 1-3 and the polish, then `gap_closure.close_plan` on a plan
the independent check rejects. The v10 row was planned before the last step existed, at
planner code that is otherwise this version's; this applies that step to each stored
plan the check rejects, from its stored states and torques (float64), exactly as `plan`
applies it to the same Stage-3 result. A plan stored feasible is copied unchanged. The
Stage-1/2 guides and the Stage-3 problem are rebuilt from the plan's job spec
(deterministic: the rebuilt guide's frame references must equal the stored ones, and the
stored verdict is recomputed first). Each finished plan's Stage-3 time gains the
closure's seconds, and its iterations a ``stage3_gap_closure`` entry; the job specs are
unchanged (the closure has no setting).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from cwbp_gym.dataset import DatasetWriter, iter_plans, read_failures, read_meta
from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_planner.build.jobs import JobSpec
from cwbp_planner.pipeline import PipelineConfig
from cwbp_planner.pipeline.assemble import assemble_plan, stage3_result
from cwbp_planner.pipeline.baselines import build_guide
from cwbp_planner.pipeline.plan import stage3_setup
from cwbp_planner.stage3.gap_closure import close_plan
from cwbp_planner.stage3.polish import check_result


def refinish(plan):
    """``plan`` after the gap closure, and the closure's seconds (None for a plan stored
    feasible)."""
    if plan.feasibility.feasible:
        return None
    spec = JobSpec.from_json(plan.job_spec)
    cfg = PipelineConfig.from_dict(json.loads(spec.planner_config))
    tb, seq = load_testbed(spec.testbed), load_sequence(spec.sequence)
    if spec.knee_style != seq.knee_style:
        seq = seq.with_knee_style(spec.knee_style)
    xy = np.asarray(spec.initial_base_xy, float)
    guide = build_guide(tb, seq, xy, cfg)
    ctx, phases, problem = stage3_setup(tb, seq, xy, cfg, guide)
    s3 = cfg.stage3
    stored = stage3_result(plan)
    report = check_result(ctx, problem, stored, s3)
    if report.feasible or report.reason != plan.feasibility.reason:
        raise SystemExit(f"{plan.job_id}: the stored verdict does not recompute: {report.reason}")
    t0 = time.perf_counter()
    result, report = close_plan(ctx, problem, s3, stored, report)
    seconds = time.perf_counter() - t0
    times = {**plan.solve_times, "stage3": plan.solve_times["stage3"] + seconds}
    iters = {**plan.solver_iterations}
    iters["stage3_gap_closure"] = result.passes["gap_closure"].iterations
    new = assemble_plan(spec, guide, phases, result, report, ctx, times, iters)
    for name, ref in plan.frame_refs.items():
        if not np.array_equal(new.frame_refs[name].control_points, ref.control_points):
            raise SystemExit(f"{plan.job_id}: the rebuilt guide differs from the stored one")
    return new, seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("inputs", type=Path, nargs="+")
    ap.add_argument("--name", default=None, help="dataset id of the result")
    args = ap.parse_args()
    meta = read_meta(next(p for p in args.inputs if p.suffix != ".jsonl"))
    meta = dataclasses.replace(
        meta,
        name=args.name or meta.name,
        created="",
        extra={**meta.extra, "finished_by": "docs/benchmark/v10_build/refinish_v10.py"},
    )
    seen, plans, failures = set(), [], []
    for src in args.inputs:
        if src.suffix == ".jsonl":  # a build journal's failures (jobs without a plan)
            failures += [json.loads(line) for line in src.read_text().splitlines() if line]
            continue
        for p in iter_plans(src):
            if p.job_id not in seen:
                seen.add(p.job_id)
                plans.append(p)
        failures += read_failures(src)
    with DatasetWriter(args.out, meta) as w:
        for p in plans:
            done = refinish(p)
            if done is None:
                w.add(p)
                continue
            new, seconds = done
            verdict = "feasible" if new.feasibility.feasible else new.feasibility.reason[:70]
            print(
                f"{p.sequence} {p.job_id}: {p.feasibility.reason[:60]} -> {verdict} "
                f"({seconds:.1f} s)",
                flush=True,
            )
            w.add(new)
        for rec in sorted({json.dumps(r, sort_keys=True) for r in failures}):
            w.add_failure(rec)
    print(f"{args.out}: {len(plans)} plans")


if __name__ == "__main__":
    main()
