"""Plot a training run's ``curve.csv`` (from ``--eval-every`` of the training examples):
evaluation return and traversal rate over env steps, titled with the run's length.

    python examples/plot_learning_curve.py runs/rsl_hole/curve.csv --out curve.png \\
        --label "rsl-rl, Hole, dev standing plans"
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path


def plot(curve: Path, out: Path, label: str = "") -> Path:
    """Write the PNG of ``curve`` to ``out``; returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with curve.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{curve} has no rows")
    steps = [int(r["env_steps"]) for r in rows]
    col = {k: [float(r[k]) for r in rows] for k in rows[0] if k != "env_steps"}
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    ax1.plot(steps, col["eval_return"], "o-", label="evaluation (deterministic, from step 0)")
    if any(v == v for v in col["train_return"]):  # not all NaN
        ax1.plot(steps, col["train_return"], ".--", label="training episodes (random starts)")
    ax1.set(ylabel="episode return")
    ax1.legend(fontsize=8)
    ax2.plot(steps, [100 * v for v in col["eval_traversal_rate"]], "o-", color="C2",
             label="traversal success [%]")  # fmt: skip
    ax2.set(xlabel="env steps", ylabel="traversal success [%]", ylim=(-5, 105))
    twin = ax2.twinx()
    twin.plot(steps, col["eval_episode_time"], "s:", color="C3", label="episode length [s]")
    twin.set_ylabel("mean evaluation episode [s]", color="C3")
    hours = col["wall_s"][-1] / 3600
    length = (f"{steps[-1]:.2g} env steps ({hours:.2g} h wall): {steps[-1] / 2e8:.2%} of the "
              "paper's 2e8")  # fmt: skip
    fig.suptitle(f"{label}\n{length}" if label else length, fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("curve", type=Path, help="curve.csv of a training run")
    ap.add_argument("--out", type=Path, default=Path("learning_curve.png"), help="PNG to write")
    ap.add_argument("--label", default="", help="title prefix (library, env, dataset)")
    args = ap.parse_args(argv)
    print(plot(args.curve, args.out, args.label))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
