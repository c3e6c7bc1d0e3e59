"""Two builds of the same jobs, paired by job id: verdict and time of each job in both,
then per sequence the feasible counts, the median and p90 times and the median time
ratio; with ``--iterations``, B's Stage-3 iterations per pass beside each job. A build's
plans are read from its dataset file or, while it runs, from its journal folder
(``OUT.parts``).

    .venv/bin/python benchmarks/compare_builds.py datasets/cwbp-g1-v8.h5 out/v9n/cwbp-g1-v9.h5.parts
        [--pair spawn] [--iterations]

Job ids hash the job spec (testbed, sequence, spawn, planner configuration), so two builds
of one planner configuration pair up whatever solver library or machine made them: the
table is how the plans of one set of jobs moved between them. Builds of two planner
configurations share no job id; ``--pair spawn`` pairs their plans by sequence, knee
style and spawn position instead.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import numpy as np

from cwbp_gym.dataset import Plan, iter_plans


def plans_of(source: Path, pair: str = "job") -> dict[str, Plan]:
    """Job id (``pair`` "job") or sequence, knee style and spawn ("spawn") -> plan of a
    dataset file or of every ``*.h5`` in a journal folder."""
    files = sorted(source.glob("*.h5")) if source.is_dir() else [source]
    return {_key(p, pair): p for f in files for p in iter_plans(f)}


def _key(p: Plan, pair: str) -> str:
    if pair == "job":
        return p.job_id
    x, y = p.initial_base_xy
    return f"{p.sequence}/{p.knee_style}/{x:+.4f},{y:+.4f}"


def _verdict(p: Plan) -> str:
    return "feasible" if p.feasibility.feasible else p.feasibility.reason.split(";")[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path, help="the first build (file or journal folder)")
    ap.add_argument("b", type=Path, help="the second build")
    ap.add_argument(
        "--pair", choices=("job", "spawn"), default="job",
        help="pair plans by job id, or by sequence, knee style and spawn [m]",
    )  # fmt: skip
    ap.add_argument("--iterations", action="store_true", help="B's Stage-3 iterations per pass")
    args = ap.parse_args()
    a, b = plans_of(args.a, args.pair), plans_of(args.b, args.pair)
    both = sorted(set(a) & set(b), key=lambda j: (a[j].sequence, tuple(a[j].initial_base_xy)))
    print(f"{len(both)} jobs in both ({len(a)} in {args.a}, {len(b)} in {args.b})\n")
    extra = " B Stage-3 iterations |" if args.iterations else ""
    print(f"| sequence | spawn [m] | job (B) | A | A [s] | B | B [s] | B / A |{extra}")
    print("|---|---|---|---|---|---|---|---|" + ("---|" if extra else ""))
    for j in both:
        pa, pb = a[j], b[j]
        x, y = pa.initial_base_xy
        ta, tb = pa.total_solve_time, pb.total_solve_time
        row = (
            f"| {pa.sequence} | ({x:+.4f}, {y:+.4f}) | {pb.job_id} | {_verdict(pa)} | {ta:.0f} | "
            f"{_verdict(pb)} | {tb:.0f} | {tb / ta:.2f} |"
        )
        if args.iterations:
            its = (f"{k.removeprefix('stage3_')} {v}" for k, v in pb.solver_iterations.items()
                   if k.startswith("stage3"))  # fmt: skip
            row += f" {', '.join(its)} |"
        print(row)
    print("\n| sequence | jobs | feasible A | feasible B | median A [s] | median B [s] "
          "| p90 A [s] | p90 B [s] | median B / A |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    groups: dict[str, list[str]] = {}
    for j in both:
        groups.setdefault(a[j].sequence, []).append(j)
    groups["all"] = both
    for seq, jobs in groups.items():
        fa = sum(a[j].feasibility.feasible for j in jobs)
        fb = sum(b[j].feasibility.feasible for j in jobs)
        ta = [a[j].total_solve_time for j in jobs]
        tb = [b[j].total_solve_time for j in jobs]
        ratio = statistics.median(y / x for x, y in zip(ta, tb, strict=True))
        print(
            f"| {seq} | {len(jobs)} | {fa} | {fb} | {statistics.median(ta):.0f} | "
            f"{statistics.median(tb):.0f} | {np.percentile(ta, 90):.0f} | "
            f"{np.percentile(tb, 90):.0f} | {ratio:.2f} |"
        )


if __name__ == "__main__":
    main()
