"""Where a plan's contact frames are while they hold a contact: per plan of a dataset and
per contact end effector, the largest distance [cm] of the frame from its surface's plane
(along the surface normal) and from its target along the surface, over the knots of the
phases that hold it. A plan whose frame is far from its surface pushes on air or inside
an obstacle, whatever its dynamics.

    .venv/bin/python benchmarks/bench_contact_placement.py [DATASET]   (default cwbp-g1-v3)
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from cwbp_gym.dataset import load_dataset
from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_gym.robot import g1
from cwbp_gym.robot.pinocchio_model import build_pinocchio_model
from cwbp_planner.stage3.testbed import stage3_phases


def placement(plan, model, data) -> dict[str, tuple[float, float]]:
    """{end effector: (largest |normal offset|, largest offset along the surface)} [m]."""
    seq = load_sequence(plan.sequence)
    tb = load_testbed(seq.testbed)
    shift = np.r_[plan.initial_base_xy - np.asarray(tb.start.base_xy), 0.0]
    phases = stage3_phases(tb, seq, shift)
    worst: dict[str, list[float]] = {}
    for k in range(len(plan.t)):
        pin.framesForwardKinematics(model, data, plan.q[k])
        for c in phases[plan.phase_index[k]].contacts:
            e = data.oMf[model.getFrameId(c.frame)].translation - c.position
            n = np.asarray(c.rotation)[:, 2]
            w = worst.setdefault(c.frame, [0.0, 0.0])
            w[0] = max(w[0], abs(float(e @ n)))
            w[1] = max(w[1], float(np.linalg.norm(e - (e @ n) * n)))
    return {f: (v[0], v[1]) for f, v in worst.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?", default="cwbp-g1-v3")
    args = ap.parse_args()
    model = build_pinocchio_model()
    data = model.createData()
    cols = g1.END_EFFECTORS
    print(f"| plan | sequence | feasible (stored) | {' | '.join(cols)} |")
    print("|---|---|---|" + "---|" * len(cols))
    for plan in load_dataset(args.dataset, feasible=None):
        w = placement(plan, model, data)
        cells = [f"{w[f][0] * 100:.1f} / {w[f][1] * 100:.1f}" if f in w else "–" for f in cols]
        print(
            f"| {plan.job_id[:8]} | {plan.sequence} | {plan.feasibility.feasible} | "
            + " | ".join(cells)
            + " |"
        )
    print("\ncells: largest offset [cm] from the surface's plane / along it from the target")


if __name__ == "__main__":
    main()
