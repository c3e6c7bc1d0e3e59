"""Stage-3 pass 2 (the collision pass) from one pass-1 plan per job, per Stage-3 setting
(with the IK reference that setting builds, its x_reg target): one CSQP solve of
``max_iter_pass2`` iterations on the pairs near the pass-1 trajectory
(no continuation, active-set rounds, feasibility stop or polish, so every setting starts
from the same iterate and runs the same iterations). Prints one markdown table: CSQP's
largest gap at iterations 10 and 20 and at the end, its constraint norm and cost at the
end, and the independent check's verdict on the last iterate. Settings are
`bench_pass1.py`'s comma-separated `Stage3Config` overrides ("shipped": none).

    .venv/bin/python benchmarks/bench_pass2.py [--jobs hole_step_on:0.0264,-0.0295]
        [--pass1 pass1_collisions=1,csqp_reg=1e-2] [--configs shipped release_exempt=1 ...]
"""

from __future__ import annotations

import argparse
import os
import platform

import crocoddyl  # noqa: F401  (loads the libraries mim_solvers links against)
import mim_solvers
import numpy as np
from bench_pass1 import overrides, setup

from cwbp_planner.stage3 import Stage3Config, solve_stage3
from cwbp_planner.stage3.collision_pass import active_collision_pairs
from cwbp_planner.stage3.csqp import (
    PassStats,
    Stage3Result,
    build_shooting_problem,
    make_solver,
    pass2_config,
    run_csqp,
)
from cwbp_planner.stage3.polish import check_result


class _Gaps(mim_solvers.CallbackAbstract):
    """The largest dynamics gap after each iteration."""

    def __init__(self) -> None:
        mim_solvers.CallbackAbstract.__init__(self)
        self.gaps: list[float] = []

    def __call__(self, solver, *args) -> None:
        self.gaps.append(max(float(np.abs(f).max()) for f in solver.fs))


def pass2(ctx, problem, xs1, us1, s3: Stage3Config) -> dict[str, object]:
    """One pass-2 CSQP solve from ``(xs1, us1)`` with ``s3``'s pass-2 settings."""
    ts = problem.knot_times(s3.dt)
    active = active_collision_pairs(ctx, s3, problem, ts, np.asarray(xs1))
    cfg2 = pass2_config(s3)
    solver = make_solver(build_shooting_problem(ctx, cfg2, problem, ts, active), cfg2)
    gaps = _Gaps()
    solver.setCallbacks([gaps])
    stats = PassStats()
    xs, us = run_csqp(solver, xs1, us1, s3.max_iter_pass2, stats, cfg2, early_stop=False)
    result = Stage3Result(
        t=ts,
        xs=np.asarray(xs),
        us=np.asarray(us),
        forces={},
        phase_index=np.array([problem.phase_at(t) for t in ts]),
    )
    report = check_result(ctx, problem, result, s3)
    n = len(gaps.gaps)
    return dict(
        seconds=stats.solve_time,
        iterations=stats.iterations,
        gaps=tuple(f"{gaps.gaps[k - 1]:.1e}" if 0 < k <= n else "-" for k in (10, 20, n)),
        constraints=stats.constraint_norm,
        cost=float(solver.cost),
        verdict="feasible" if report.feasible else report.reason,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", nargs="+", default=["hole_step_on:0.0264,-0.0295"])
    ap.add_argument("--pass1", default="pass1_collisions=1,csqp_reg=1e-2")
    ap.add_argument(
        "--configs",
        nargs="+",
        default=["shipped", "release_exempt=1", "release_exempt=1,adaptive_rho_tolerance=1"],
    )
    args = ap.parse_args()
    print(f"{platform.node()}, {os.cpu_count()} CPUs, one pass at a time; pass 1: {args.pass1}\n")
    print(
        "| sequence | spawn [m] | pass 2 | iterations | s | largest gap at 10 / 20 / end "
        "| constraints | cost | check |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    first = Stage3Config(**overrides(args.pass1))
    for job in args.jobs:
        sequence, _, spawn = job.partition(":")
        xy = np.array([float(v) for v in spawn.split(",")])
        ctx, problem, guide = setup(sequence, xy, first)
        plan1 = solve_stage3(problem, first, ctx, only_pass1=True)
        for name in args.configs:
            s3 = Stage3Config(**overrides(name))
            # The setting's own IK reference (the x_reg target): release_exempt moves it.
            ctx2, problem2, _ = setup(sequence, xy, s3, guide)
            r = pass2(ctx2, problem2, plan1.xs, plan1.us, s3)
            print(
                f"| {sequence} | ({xy[0]:+.4f}, {xy[1]:+.4f}) | {name} | {r['iterations']} | "
                f"{r['seconds']:.0f} | {' / '.join(r['gaps'])} | {r['constraints']:.1e} | "
                f"{r['cost']:.0f} | {r['verdict']} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
