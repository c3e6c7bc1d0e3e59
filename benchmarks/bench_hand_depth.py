"""How deep the env's MuJoCo hands are in the obstacles where a plan holds a palm: per plan
of a dataset, the largest depth [cm] of ``col_left_hand``/``col_right_hand`` into any
obstacle geom of the env's scene (``mujoco.mj_geomDistance``) over the knots whose phase
holds a palm, with the held palm's largest tilt [deg] (its normal against the surface's).
The issue's target: ≤ 1 cm on every feasible plan.

    .venv/bin/python benchmarks/bench_hand_depth.py [DATASET ...]   (default: the envs')
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from cwbp_gym.dataset import load_dataset
from cwbp_gym.envs.registration import DEFAULT_DATASET
from cwbp_gym.robot import g1
from cwbp_gym.robot.state import pin_to_mj_qpos
from cwbp_gym.scenes.builder import build_scene_model, env_geom_ids

HANDS = {"left_palm": "col_left_hand", "right_palm": "col_right_hand"}


def hand_depth(plan) -> tuple[float, str, float, float]:
    """(largest depth [m], hand geom, time [s], largest held-palm tilt [rad])."""
    model = build_scene_model(plan.testbed)
    data = mujoco.MjData(model)
    obstacles = env_geom_ids(model)
    fromto = np.zeros(6)
    worst, where, when, tilt = 0.0, "-", float("nan"), 0.0
    for k in range(plan.n_knots):
        phase = plan.phase_index[k]
        held = [p for p in g1.PALM_FRAMES if plan.active_contacts[phase, g1.END_EFFECTORS.index(p)]]
        if not held:
            continue
        data.qpos[:] = pin_to_mj_qpos(plan.q[k])
        mujoco.mj_kinematics(model, data)
        for palm in held:
            normal = plan.contact_normals[phase, g1.END_EFFECTORS.index(palm)]
            z = data.site_xmat[model.site(palm).id].reshape(3, 3)[:, 2]
            tilt = max(tilt, float(np.arccos(np.clip(z @ normal, -1.0, 1.0))))
        for palm in held:
            geom = model.geom(HANDS[palm]).id
            for o in obstacles:
                d = -mujoco.mj_geomDistance(model, data, geom, o, 0.05, fromto)
                if d > worst:
                    worst, where, when = d, HANDS[palm], float(plan.t[k])
    return worst, where, when, tilt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("datasets", nargs="*", default=[DEFAULT_DATASET])
    a = ap.parse_args()
    print("| dataset | plan | sequence | spawn [m] | feasible | hand depth [cm] | hand, t [s] "
          "| held-palm tilt [deg] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for name in a.datasets:
        for plan in load_dataset(name, feasible=None, verify=False).plans:
            if not plan.active_contacts[:, [g1.END_EFFECTORS.index(p) for p in HANDS]].any():
                continue
            depth, geom, t, tilt = hand_depth(plan)
            xy = ", ".join(f"{v:+.3f}" for v in plan.initial_base_xy)
            print(
                f"| {name} | {plan.job_id[:8]} | {plan.sequence} | ({xy}) "
                f"| {plan.feasibility.feasible} | {depth * 100:.2f} | {geom}, {t:.2f} "
                f"| {np.degrees(tilt):.1f} |"
            )


if __name__ == "__main__":
    main()
