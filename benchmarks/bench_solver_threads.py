"""CSQP pass-1 iteration time against solver threads and concurrent planner processes.

A build or benchmark with ``--workers P`` runs P planner processes, each with one solver
thread unless ``CWBP_SOLVER_THREADS`` asks for more (crocoddyl's OpenMP loops:
``calc``/``calcDiff``, CSQP's backward passes; `cwbp_planner.threads`). This script builds
one Stage-3 pass-1 problem (the registry sequence ``--sequence`` from its testbed's nominal
start, the full pipeline's first-attempt settings), then in P spawned processes at once,
each with T threads (``CWBP_SOLVER_THREADS``), times ``--iters`` CSQP iterations from the
seed. Prints one markdown table: s per iteration (mean over the processes), and the
throughput (plans' iterations per second, all processes) relative to one process with one
thread, measured in the same run.

    .venv/bin/python benchmarks/bench_solver_threads.py [--sequence obstructed_left_step]
        [--iters 4] [--configs 1x1,1x2,2x1,2x2]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import pickle
import tempfile
import time
from pathlib import Path


def _problem(sequence: str):
    """(stage-3 problem, its config, context) of ``sequence`` from the nominal start."""
    import numpy as np

    from cwbp_gym.registry import load_sequence, load_testbed
    from cwbp_planner.pipeline import pipeline_config
    from cwbp_planner.pipeline.baselines import build_guide
    from cwbp_planner.pipeline.plan import stage3_inputs, stage3_problem
    from cwbp_planner.stage3 import RobotContext

    seq = load_sequence(sequence)
    tb = load_testbed(seq.testbed)
    cfg = pipeline_config("full")
    base_xy = np.asarray(tb.start.base_xy, float)
    guide = build_guide(tb, seq, base_xy, cfg)
    q0, phases, obstacles = stage3_inputs(tb, seq, base_xy)
    ctx = RobotContext.build(obstacles, tb.joint_limits)
    return stage3_problem(ctx, cfg.stage3, q0, phases, guide, obstacles), cfg.stage3, ctx


def _seed(sequence: str, path: Path) -> None:
    """Pickle the seed (xs, us) of ``sequence``'s pass-1 problem to ``path``."""
    import numpy as np

    from cwbp_planner.stage3 import csqp as S

    problem, s3, ctx = _problem(sequence)
    ts = problem.knot_times(s3.dt)
    xs = [np.asarray(problem.state_reference(t), float) for t in ts]
    xs[0] = np.asarray(problem.x0, float)
    us = S.build_shooting_problem(ctx, s3, problem, ts).quasiStatic(xs[:-1])
    path.write_bytes(pickle.dumps((xs, us)))


def _child(sequence: str, seed: str, threads: int, iters: int, barrier, queue) -> None:
    os.environ["CWBP_SOLVER_THREADS"] = str(threads)
    from cwbp_planner.stage3 import csqp as S

    problem, s3, ctx = _problem(sequence)
    xs, us = pickle.loads(Path(seed).read_bytes())
    shooting = S.build_shooting_problem(ctx, s3, problem, problem.knot_times(s3.dt))
    solver = S.make_solver(shooting, s3)
    barrier.wait()
    t0 = time.perf_counter()
    solver.solve(xs, us, iters, False)
    queue.put((time.perf_counter() - t0) / max(1, int(solver.iter)))


def _measure(sequence: str, seed: Path, procs: int, threads: int, iters: int) -> float:
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(procs), ctx.Queue()
    children = [
        ctx.Process(target=_child, args=(sequence, str(seed), threads, iters, barrier, queue))
        for _ in range(procs)
    ]
    for c in children:
        c.start()
    times = [queue.get() for _ in children]
    for c in children:
        c.join()
    return sum(times) / len(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequence", default="obstructed_left_step")
    ap.add_argument("--iters", type=int, default=4, help="CSQP iterations timed (4)")
    ap.add_argument("--configs", default="1x1,1x2,2x1,2x2", help="PROCESSESxTHREADS, ...")
    args = ap.parse_args()
    configs = [tuple(int(v) for v in c.split("x")) for c in args.configs.split(",")]
    if (1, 1) not in configs:
        configs.insert(0, (1, 1))
    with tempfile.TemporaryDirectory() as tmp:
        seed = Path(tmp) / "seed.pkl"
        _seed(args.sequence, seed)
        rows = {(p, t): _measure(args.sequence, seed, p, t, args.iters) for p, t in configs}
    base = rows[(1, 1)]
    print(f"\nCSQP pass 1, {args.sequence}, {args.iters} iterations, {os.cpu_count()} CPUs\n")
    print("| processes | threads each | s / iteration | throughput vs 1x1 |")
    print("|---|---|---|---|")
    for (p, t), sec in rows.items():
        print(f"| {p} | {t} | {sec:.2f} | {p * base / sec:.2f} |")


if __name__ == "__main__":
    main()
