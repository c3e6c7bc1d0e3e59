"""The plans of a (partial) build beside `cwbp-g1-v10`'s plans for the same spawns: one
markdown row per plan (verdict, total time [s], the ratio to v10's, the Stage-3 iterations
per pass), then the counts and median times per sequence; optionally one JSON line per
plan.

    .venv/bin/python docs/benchmark/v11_build/compare_v10.py PARTS_DIR [PLANS.jsonl]
        [--v10 datasets/cwbp-g1-v10.h5]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cwbp_gym.dataset import iter_plans


def _verdict(plan) -> str:
    return "feasible" if plan.feasibility.feasible else "infeasible"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("parts", type=Path, help="a build's .parts folder (one file per job)")
    ap.add_argument("jsonl", type=Path, nargs="?", help="write one JSON line per plan here")
    ap.add_argument("--v10", default="datasets/cwbp-g1-v10.h5")
    args = ap.parse_args()
    v10 = {(p.sequence, tuple(np.round(p.initial_base_xy, 4))): p for p in iter_plans(args.v10)}
    lines = []
    rows = []
    print(
        "| sequence | spawn [m] | v11 | v11 time [s] | v10 | v10 time [s] | ratio "
        "| v11 Stage-3 iterations |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for f in sorted(args.parts.glob("*.h5"), key=lambda f: f.stat().st_mtime):
        for p in iter_plans(f):
            key = (p.sequence, tuple(np.round(p.initial_base_xy, 4)))
            old = v10[key]
            iters = {
                k.removeprefix("stage3_"): v
                for k, v in p.solver_iterations.items()
                if k.startswith("stage3")
            }
            t_new, t_old = p.total_solve_time, old.total_solve_time
            print(
                f"| {p.sequence} | ({key[1][0]:+.4f}, {key[1][1]:+.4f}) | {_verdict(p)} | "
                f"{t_new:.0f} | {_verdict(old)} | {t_old:.0f} | {t_new / t_old:.2f} | "
                f"{', '.join(f'{k} {v}' for k, v in iters.items())} |"
            )
            rows.append(
                (p.sequence, p.feasibility.feasible, t_new, old.feasibility.feasible, t_old)
            )
            fe = p.feasibility
            lines.append(
                {
                    "job": p.job_id,
                    "sequence": p.sequence,
                    "xy": [float(v) for v in key[1]],
                    "feasible": bool(fe.feasible),
                    "reason": fe.reason,
                    "defect": fe.dynamics_defect,
                    "penetration": fe.max_penetration,
                    "solve_times": {k: round(v, 1) for k, v in p.solve_times.items()},
                    "iterations": dict(p.solver_iterations),
                }
            )
    if args.jsonl:
        args.jsonl.write_text("".join(json.dumps(line) + "\n" for line in lines))
    t_new = np.array([r[2] for r in rows])
    t_old = np.array([r[4] for r in rows])
    print(
        f"\n{len(rows)} plans: v11 {sum(r[1] for r in rows)} feasible, v10 "
        f"{sum(r[3] for r in rows)} on the same spawns; median time v11 {np.median(t_new):.0f} s, "
        f"v10 {np.median(t_old):.0f} s; p90 v11 {np.percentile(t_new, 90):.0f} s, v10 "
        f"{np.percentile(t_old, 90):.0f} s; summed v11 {t_new.sum():.0f} s, v10 "
        f"{t_old.sum():.0f} s (ratio {t_new.sum() / t_old.sum():.2f})\n"
    )
    for seq in sorted({r[0] for r in rows}):
        s = [r for r in rows if r[0] == seq]
        print(
            f"- {seq}: v11 {sum(r[1] for r in s)}/{len(s)} feasible, median "
            f"{np.median([r[2] for r in s]):.0f} s; v10 {sum(r[3] for r in s)}/{len(s)}, "
            f"median {np.median([r[4] for r in s]):.0f} s"
        )


if __name__ == "__main__":
    main()
