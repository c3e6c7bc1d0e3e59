"""The natively built libmim-solvers against the PyPI wheel's: pass-1 CSQP iterations of
registry sequences (shipped settings, from the IK reference), each library in its own
subprocess, alternated, on one thread. Prints one markdown table: seconds per SQP
iteration and per QP (``computeDirection``, the best of three on the last iterate), the
ratio to the wheel, and how far the two libraries' iterates end apart.

    .venv/bin/python benchmarks/bench_native_solvers.py [--sequences hole_step_over]
        [--iterations 8] [--repeats 2]

Needs the native build installed (``make native-solvers``) and the wheel's library it
kept (`cwbp_planner.native.wheel_library_dir`); prints a line and does nothing without.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def child(sequence: str, iterations: int, out: Path) -> None:
    """Time ``iterations`` pass-1 CSQP iterations of ``sequence``; write the timings and
    the final iterate to ``out`` (npz) and one JSON line to stdout."""
    import numpy as np

    from cwbp_gym.registry import load_sequence, load_testbed
    from cwbp_planner.native import describe_solver_build
    from cwbp_planner.pipeline import pipeline_config
    from cwbp_planner.pipeline.baselines import build_guide
    from cwbp_planner.pipeline.plan import stage3_setup
    from cwbp_planner.stage3.csqp import build_shooting_problem, make_solver

    seq = load_sequence(sequence)
    tb = load_testbed(seq.testbed)
    cfg = pipeline_config("full", testbed=tb.name)
    xy = np.asarray(tb.start.base_xy, float)
    ctx, _, problem = stage3_setup(tb, seq, xy, cfg, build_guide(tb, seq, xy, cfg))
    ts = problem.knot_times(cfg.stage3.dt)
    xs0 = problem.seed_states(ts)
    shooting = build_shooting_problem(ctx, cfg.stage3, problem, ts)
    solver = make_solver(shooting, cfg.stage3)
    t0 = time.perf_counter()
    solver.solve(xs0, shooting.quasiStatic(xs0[:-1]), iterations, False)
    per = (time.perf_counter() - t0) / max(1, int(solver.iter))
    solver.calc(True)
    qp = []
    for _ in range(3):
        t1 = time.perf_counter()
        solver.computeDirection(True)
        qp.append(time.perf_counter() - t1)
    np.savez(out, xs=np.array(solver.xs), us=np.array(solver.us))
    print(
        json.dumps(
            {
                "build": describe_solver_build(),
                "knots": len(ts),
                "iterations": int(solver.iter),
                "per_iteration": per,
                "qp": min(qp),
                "max_qp_iters": int(solver.max_qp_iters),
            }
        )
    )


def run_child(sequence: str, iterations: int, out: Path, wheel_dir: Path | None) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", CWBP_SOLVER_THREADS="1")
    if wheel_dir is not None:
        env["LD_LIBRARY_PATH"] = f"{wheel_dir}:{env.get('LD_LIBRARY_PATH', '')}".rstrip(":")
    cmd = [sys.executable, __file__, "--child", sequence, str(iterations), str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", default="hole_step_over")
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--child", nargs=3, metavar=("SEQ", "ITERS", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], int(args.child[1]), Path(args.child[2]))
        return

    import numpy as np

    from cwbp_planner.native import solver_build, wheel_library_dir

    build = solver_build()
    if not build.native:
        print("skipped: the native libmim-solvers is not installed (make native-solvers)")
        return
    wheel_dir = wheel_library_dir(build.library)
    if not (wheel_dir / build.library.name).exists():
        raise SystemExit(f"the wheel's library is not in {wheel_dir}")
    print(
        f"pass 1, {args.iterations} CSQP iterations from the IK reference, one thread, "
        f"{os.cpu_count()} CPUs; libraries alternated, {args.repeats} runs each\n"
    )
    print(
        "| sequence | knots | ADMM iterations | library | s / iteration | QP [s] | ratio "
        "| max abs. state diff. |"
    )
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for seq in args.sequences.split(","):
            runs: dict[str, list[dict]] = {"wheel": [], "native": []}
            for r in range(args.repeats):
                for name, wd in (("wheel", wheel_dir), ("native", None)):
                    out = Path(tmp) / f"{name}{r}.npz"
                    runs[name].append(run_child(seq, args.iterations, out, wd))
            a, b = (np.load(Path(tmp) / f"{n}0.npz") for n in ("wheel", "native"))
            diff = float(np.abs(a["xs"] - b["xs"]).max())
            base = min(x["per_iteration"] for x in runs["wheel"])
            for name in ("wheel", "native"):
                per = min(x["per_iteration"] for x in runs[name])
                qp = min(x["qp"] for x in runs[name])
                r0 = runs[name][0]
                print(
                    f"| {seq} | {r0['knots']} | {r0['max_qp_iters']} | {r0['build']} | "
                    f"{per:.3f} | {qp:.3f} | {per / base:.2f} | "
                    f"{'' if name == 'wheel' else f'{diff:.1e}'} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
