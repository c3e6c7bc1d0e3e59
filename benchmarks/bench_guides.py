"""Kinematic guides: Stage 1 and Stage 2 wall time per testbed/sequence over seeded initial
base positions in the spawn domain, beside the paper's Stage-2 times (§V).

Stage 1's time includes building the problem (region search, chains, rows); Stage 2's its
own setup (proxy pairs) and solve. One warm-up plan per testbed is run first and not timed
(it fills the per-process padding cache, ~1 s). Prints one markdown table.

    .venv/bin/python benchmarks/bench_guides.py [--trials 10] [--seed 0]
        [--sequences hole_step_over ...] [--no-warmup]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from cwbp_gym.errors import PlanInfeasible
from cwbp_gym.registry import list_sequences, load_sequence, load_testbed
from cwbp_planner.guides.solve import GuideConfig, check_guide, plan_guide

#: Paper §V, Stage 2 alone: mean (std) [s] per testbed (i7-14650HX).
PAPER_STAGE2 = {"TiltedStairs": "70 (59)", "Hole": "78 (9)", "ObstructedHole": "128 (61)"}


def _ms(values: list[float]) -> str:
    if not values:
        return "-"
    return f"{np.mean(values):.2f} ({np.std(values):.2f})"


def bench(sequence: str, trials: int, seed: int, cfg: GuideConfig) -> dict:
    seq = load_sequence(sequence)
    tb = load_testbed(seq.testbed)
    rng = np.random.default_rng([seed, list_sequences().index(sequence)])
    xs = rng.uniform(*tb.spawn.x, trials)
    ys = rng.uniform(*tb.spawn.y, trials)
    out = {"testbed": tb.name, "t1": [], "t2": [], "it1": [], "it2": [], "alpha": [], "ok": 0}
    for x, y in zip(xs, ys, strict=True):
        try:
            guide = plan_guide(tb, seq, (float(x), float(y)), cfg)
        except PlanInfeasible as exc:
            print(f"  {sequence} ({x:.3f}, {y:.3f}): {exc}")
            continue
        out["ok"] += 1
        out["t1"].append(guide.stats["stage1"].time)
        out["it1"].append(guide.stats["stage1"].iterations)
        if "stage2" in guide.stats:
            out["t2"].append(guide.stats["stage2"].time)
            out["it2"].append(guide.stats["stage2"].iterations)
        out["alpha"].append(check_guide(tb, seq, (x, y), guide).alpha_dense)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10, help="initial positions per sequence")
    ap.add_argument("--seed", type=int, default=0, help="seed of the position sampling")
    ap.add_argument("--sequences", nargs="*", default=None, help="default: all registered")
    ap.add_argument("--no-warmup", action="store_true", help="time the first plan too")
    a = ap.parse_args()
    cfg = GuideConfig()
    sequences = a.sequences or list_sequences()
    if not a.no_warmup:
        for tb_name in sorted({load_sequence(s).testbed for s in sequences}):
            first = next(s for s in sequences if load_sequence(s).testbed == tb_name)
            tb = load_testbed(tb_name)
            plan_guide(tb, load_sequence(first), tb.start.base_xy, cfg)
    rows = []
    t0 = time.perf_counter()
    for s in sequences:
        r = bench(s, a.trials, a.seed, cfg)
        total = [x + y for x, y in zip(r["t1"], r["t2"], strict=False)]
        rows.append(
            f"| {r['testbed']} | {s} | {r['ok']}/{a.trials} | {_ms(r['t1'])} | {_ms(r['t2'])} "
            f"| {_ms(total)} | {np.mean(r['it1']):.0f} / {np.mean(r['it2']):.0f} "
            f"| {min(r['alpha']):.3f} | {PAPER_STAGE2.get(r['testbed'], '-')} |"
        )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"\nGuides, {a.trials} seeded spawn positions per sequence (seed {a.seed}); "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load {load:.1f}; "
        f"{time.perf_counter() - t0:.0f} s in all\n"
    )
    print(
        "| testbed | sequence | solved | Stage 1 [s] mean (std) | Stage 2 [s] mean (std) "
        "| Stage 1+2 [s] | IPOPT iterations S1 / S2 | min α dense (20/segment) "
        "| paper Stage 2 [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
