"""Stage-3 pass 1 alone (the dynamic pass; collision constraints only with
``pass1_collisions``), per (sequence, spawn) and Stage-3 setting, one at a time in one
process: how far its plan is from dynamically consistent when it ends, by CSQP's own
norms and by the independent check's dynamics defect. A setting is a comma-separated
list of `Stage3Config` overrides ("shipped": none; a tuple's items joined by ":", e.g.
``contact_gains=100:25``). Prints one markdown table; ratios are to the first setting's
pass-1 time on the same plan.

    .venv/bin/python benchmarks/bench_pass1.py [--jobs hole_step_on:-0.0019,0.0135 ...]
        [--configs shipped csqp_reg=1e-2]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import numpy as np

from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_planner.pipeline import pipeline_config
from cwbp_planner.pipeline.baselines import build_guide
from cwbp_planner.pipeline.plan import stage3_inputs, stage3_problem
from cwbp_planner.stage3 import RobotContext, Stage3Config, solve_stage3
from cwbp_planner.stage3.polish import check_result

#: (sequence, spawn [m]) of cwbp-g1-v5's plans, one or two per sequence.
JOBS = (
    "hole_step_on:-0.0019,0.0135",
    "hole_step_on:0.0264,-0.0295",
    "hole_step_over:0.0073,-0.049",
    "obstructed_left_step:-0.0433,-0.0469",
    "obstructed_right_step:-0.0235,-0.0455",
    "tilted_stairs_opposing_hand_foot:-0.0036,0.0031",
)


def overrides(text: str) -> dict[str, object]:
    """``"a=1,b=x"`` as `Stage3Config` field values of the fields' types."""
    if text == "shipped":
        return {}
    fields = {f.name: f for f in dataclasses.fields(Stage3Config)}
    out: dict[str, object] = {}
    for item in text.split(","):
        name, _, value = item.partition("=")
        if name not in fields:
            raise SystemExit(f"unknown Stage3Config field {name!r} in {text!r}")
        default = getattr(Stage3Config(), name)
        if isinstance(default, tuple):  # "contact_gains=100:25"
            out[name] = tuple(type(d)(v) for d, v in zip(default, value.split(":"), strict=True))
            continue
        kind = float if default is None else type(default)
        out[name] = value in ("1", "true", "True") if kind is bool else kind(value)
    return out


def setup(sequence: str, xy: np.ndarray, s3: Stage3Config, guide=None):
    """The robot context, the Stage-3 problem and the guides of one job, as the full
    pipeline builds them (Stages 1-2 unless ``guide`` is given: they do not depend on
    ``s3``)."""
    seq = load_sequence(sequence)
    tb = load_testbed(seq.testbed)
    if guide is None:
        guide = build_guide(tb, seq, xy, dataclasses.replace(pipeline_config("full"), stage3=s3))
    q0, phases, obstacles = stage3_inputs(tb, seq, xy)
    ctx = RobotContext.build(obstacles, tb.joint_limits)
    return ctx, stage3_problem(ctx, s3, q0, phases, guide, obstacles), guide


def pass1(sequence: str, xy: np.ndarray, s3: Stage3Config) -> dict[str, object]:
    """Pass 1 of the full pipeline's Stage 3 on one job; its stats and the check's verdict."""
    ctx, problem, _ = setup(sequence, xy, s3)
    t0 = time.perf_counter()
    result = solve_stage3(problem, s3, ctx, only_pass1=True)
    seconds = time.perf_counter() - t0
    report = check_result(ctx, problem, result, s3)
    st = result.passes["pass1"]
    return dict(
        seconds=seconds,
        iterations=st.iterations,
        ran_away="pass1_filter" in result.passes,
        gaps=st.gap_norm,
        constraints=st.constraint_norm,
        defect=report.dynamics_defect,
        limits=max(report.joint_position_violation, report.torque_violation),
        penetration=report.max_penetration,
        contact=(report.contact_offset, report.contact_slip),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", nargs="+", default=list(JOBS), help="sequence:x,y [m]")
    ap.add_argument("--configs", nargs="+", default=["shipped", "csqp_reg=1e-2"])
    args = ap.parse_args()
    print(f"{platform.node()}, {os.cpu_count()} CPUs, one pass at a time\n")
    print(
        "| sequence | spawn [m] | Stage 3 | pass 1 [s] | ratio | iterations | s / iteration "
        "| CSQP gaps | CSQP constraints | check defect | limits | penetration [cm] "
        "| contacts off / along [cm] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for job in args.jobs:
        sequence, _, spawn = job.partition(":")
        xy = np.array([float(v) for v in spawn.split(",")])
        base = None
        for name in args.configs:
            r = pass1(sequence, xy, Stage3Config(**overrides(name)))
            base = base or r["seconds"]
            its = f"{r['iterations']}" + (" (filter ran away; merit)" if r["ran_away"] else "")
            print(
                f"| {sequence} | ({xy[0]:+.4f}, {xy[1]:+.4f}) | {name} | {r['seconds']:.0f} | "
                f"{r['seconds'] / base:.2f} | {its} | {r['seconds'] / r['iterations']:.2f} | "
                f"{r['gaps']:.1e} | {r['constraints']:.1e} | {r['defect']:.1e} | "
                f"{r['limits']:.1e} | {100 * r['penetration']:.1f} | "
                f"{100 * r['contact'][0]:.2f} / {100 * r['contact'][1]:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
