"""Cost of one Stage-3 CSQP iteration by QP setting: pass 1 of one registry sequence
(its shooting problem from the IK reference, no collision pairs), timed over a few SQP
iterations in one process, one setting at a time. Prints one markdown table: seconds per
SQP iteration, of it the QP (``computeDirection``) and calc/calcDiff, as ratios to the
first row.

    OMP_NUM_THREADS=1 CWBP_SOLVER_THREADS=1 .venv/bin/python benchmarks/bench_csqp_iteration.py \
        [--sequence hole_step_over] [--iterations 3]

Rows: ``limit_rows`` ("state": 66 rows on the state difference, 12 of them unbounded;
"joints": the 27 joint positions), ``rho_update_interval`` (ADMM iterations between
refactorisations of the Riccati recursion) and ``equality_qp_initial_guess`` (one more
unconstrained backward pass per SQP iteration).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before libgomp loads (pinocchio, crocoddyl)

import numpy as np

from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_planner.pipeline import pipeline_config
from cwbp_planner.pipeline.baselines import build_guide
from cwbp_planner.pipeline.plan import stage3_setup
from cwbp_planner.stage3.csqp import build_shooting_problem, make_solver

#: (limit_rows, rho_update_interval, equality_qp_initial_guess); the first is shipped.
SETTINGS = [
    ("state", 25, True),
    ("state", 25, False),
    ("state", 50, False),
    ("joints", 25, True),
    ("joints", 25, False),
    ("joints", 50, False),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequence", default="hole_step_over")
    ap.add_argument("--iterations", type=int, default=3)
    args = ap.parse_args()
    cfg = pipeline_config("full")
    seq = load_sequence(args.sequence)
    tb = load_testbed(seq.testbed)
    xy = np.asarray(tb.start.base_xy, float)
    ctx, _, problem = stage3_setup(tb, seq, xy, cfg, build_guide(tb, seq, xy, cfg))
    ts = problem.knot_times(cfg.stage3.dt)
    xs0 = problem.seed_states(ts)
    print(
        f"{args.sequence}, {len(ts)} knots, {args.iterations} SQP iterations per row, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs\n"
    )
    print(
        "| limit rows | rho update interval | equality-QP guess | s / iteration | QP [s] "
        "| calc + calcDiff [s] | ratio |"
    )
    print("|---|---|---|---|---|---|---|")
    base = None
    for rows, interval, guess in SETTINGS:
        s3 = dataclasses.replace(
            cfg.stage3,
            limit_rows=rows,
            rho_update_interval=interval,
            equality_qp_initial_guess=guess,
        )
        shooting = build_shooting_problem(ctx, s3, problem, ts)
        solver = make_solver(shooting, s3)
        solver.solve(xs0, shooting.quasiStatic(xs0[:-1]), 1, False)  # warm: rho, duals
        t0 = time.perf_counter()
        solver.solve(list(solver.xs), list(solver.us), args.iterations, False)
        per = (time.perf_counter() - t0) / max(1, int(solver.iter))
        t0 = time.perf_counter()
        solver.calc(True)
        calc = time.perf_counter() - t0
        t0 = time.perf_counter()
        solver.computeDirection(True)
        qp = time.perf_counter() - t0
        base = base or per
        print(
            f"| {rows} | {interval} | {guess} | {per:.2f} | {qp:.2f} | {calc:.2f} | "
            f"{per / base:.2f} |",
            flush=True,
        )
        shooting = solver = None


if __name__ == "__main__":
    main()
