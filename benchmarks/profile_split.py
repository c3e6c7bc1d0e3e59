"""Where a plan's time goes: a py-spy raw profile (``py-spy record --native --format raw``)
split by the frames on each stack, once by kind of work and once by planner pass. Prints
two markdown tables of shares [%] of the samples. A stack counts for the first rule that
matches it, in the order listed.

    py-spy record --native -r 5 --format raw -o prof.txt -- .venv/bin/python \\
        benchmarks/bench_stage3_speed.py --sequences hole_step_on --configs shipped
    .venv/bin/python benchmarks/profile_split.py prof.txt
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

#: (label, substrings of a stack, any of which puts the stack under that label).
KINDS: list[tuple[str, tuple[str, ...]]] = [
    ("gap closure in the stop tests", ("gap_closure.py",)),
    ("independent check / rollout", ("check_plan", "rollout", "feasibility.py")),
    ("Python collision residual", ("collision_residual.py",)),
    ("CSQP QP (ADMM)", ("computeDirection", "backwardPass", "update_lagrangian")),
    ("crocoddyl calcDiff", ("calcDiff",)),
    ("line search", ("tryStep", "lineSearch", "merit", "Merit")),
    ("crocoddyl calc", ("::calc", "calc (")),
    ("setup", ("build_shooting_problem", "make_solver")),
]
PASSES: list[tuple[str, tuple[str, ...]]] = [
    ("polish", ("polish_stage3",)),
    ("warm start: retargeting the source plan", ("warm_start_result",)),
    ("gap closure of the plan (close_plan)", ("close_plan",)),
    ("pass 2 (continuation, active set)", ("collision_pass (", "solve_pass2")),
    ("pass 1", ("solve_stage3",)),
    ("guides (Stages 1-2)", ("plan_guide", "guides/")),
    ("IK reference", ("reference.py",)),
    ("independent check after the passes", ("check_plan", "check_result")),
]


def split(lines, rules: list[tuple[str, tuple[str, ...]]]) -> tuple[collections.Counter, int]:
    """Samples per label of ``rules`` ("other" for none) over py-spy raw ``lines``
    (``frame;frame;... count``), and the total."""
    counts: collections.Counter = collections.Counter()
    total = 0
    for line in lines:
        stack, _, n = line.rstrip().rpartition(" ")
        if not stack or not n.isdigit():
            continue
        total += int(n)
        label = next((name for name, keys in rules if any(k in stack for k in keys)), "other")
        counts[label] += int(n)
    return counts, total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profile", type=Path, help="py-spy --format raw output")
    args = ap.parse_args()
    lines = args.profile.read_text().splitlines()
    for title, rules in (("kind", KINDS), ("pass", PASSES)):
        counts, total = split(lines, rules)
        if title == "kind":
            print(f"{args.profile}: {total} samples")
        print(f"\n| by {title} | share |\n|---|---|")
        for label, n in counts.most_common():
            print(f"| {label} | {100 * n / max(total, 1):.1f} % |")


if __name__ == "__main__":
    main()
