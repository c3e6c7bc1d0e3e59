"""For stored warm-started jobs: the independent check of the retargeted guess from each
of its ``k`` closest feasible sources, before and after the gap closure, beside the job's
stored verdict. What `docs/benchmark/warm_start.md` ("Which source") measured to see
whether a cheap check predicts which source a warm start can finish.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/rank_sources.py out/v13/warm_v12.h5 3 JOB_ID ...
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from cwbp_gym.dataset import iter_plans, load_dataset
from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_planner.build.jobs import JobSpec, reassign_warm_start, split_warm_start
from cwbp_planner.pipeline.baselines import build_guide
from cwbp_planner.pipeline.config import PipelineConfig
from cwbp_planner.pipeline.plan import stage3_inputs, stage3_setup
from cwbp_planner.stage3.feasibility import violation
from cwbp_planner.stage3.gap_closure import close_plan
from cwbp_planner.stage3.warm_start import warm_start_result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", help="the warm-started build")
    ap.add_argument("k", type=int, help="sources per job, closest first")
    ap.add_argument("job_ids", nargs="+")
    a = ap.parse_args()
    sources: dict[str, dict] = {}
    for p in iter_plans(a.dataset, a.job_ids):
        spec = JobSpec.from_json(p.job_spec)
        cfg = PipelineConfig.from_dict(json.loads(spec.planner_config))
        tb, seq = load_testbed(spec.testbed), load_sequence(spec.sequence)
        xy = np.asarray(spec.initial_base_xy)
        src_ds, ids = split_warm_start(reassign_warm_start(spec, candidates=a.k).warm_start)
        if src_ds not in sources:
            sources[src_ds] = {q.job_id: q for q in load_dataset(src_ds).plans}
        pool = [sources[src_ds][j] for j in ids]  # the k closest, closest first
        guide = build_guide(tb, seq, xy, cfg)
        ctx, _, problem = stage3_setup(tb, seq, xy, cfg, guide)
        verdict = "feasible" if p.feasibility.feasible else "infeasible"
        print(f"{p.job_id} {spec.sequence}: stored {verdict}, {p.total_solve_time:.0f} s")
        for rank, src in enumerate(pool):
            t0 = time.perf_counter()
            _, phases, _ = stage3_inputs(tb, seq, src.initial_base_xy)
            guess, rep = warm_start_result(ctx, cfg.stage3, problem, src, phases)
            t1 = time.perf_counter()
            _, closed = close_plan(ctx, problem, cfg.stage3, guess, rep)
            t2 = time.perf_counter()
            kind = "warm" if json.loads(src.job_spec).get("warm_start") else "scratch"
            dist = np.linalg.norm(src.initial_base_xy - xy) * 100
            print(
                f"  rank {rank} {src.job_id} ({kind}, {dist:.1f} cm): guess violation "
                f"{violation(rep):.1f} ({t1 - t0:.1f} s); closed {violation(closed):.2f}, "
                f"feasible {closed.feasible} ({t2 - t1:.1f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
