"""Development datasets for the envs while the planner's shipped dataset does not exist.

`standing_plan`: the G1's standing posture (`cwbp_gym.robot.standing_qpos`) at a base
(x, y), held still for ``duration`` seconds: v = 0, τ = 0 (not gravity compensating: the
env never feeds torques forward), one contact phase with both feet down carrying half the
weight each, frame references constant at the posture's forward kinematics. Physically
meaningful for the env (a consistent, reachable, collision-free state) but
``plan_kind="synthetic"``: not a plan of the paper. Note that the G1's "tracking" PD gains
alone do not hold it standing (see `cwbp_gym.robot.g1`): with zero residual it drifts and
falls over seconds; the policy is what balances.

``python -m cwbp_gym.envs.devdata --out dev.h5 [--duration 4] [--testbeds Hole,TiltedStairs]``
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np

import cwbp_gym
from cwbp_gym.dataset import (
    DatasetMeta,
    Feasibility,
    FrameReference,
    Plan,
    RobotLayout,
    git_revision,
    write_dataset,
)
from cwbp_gym.registry import (
    definition_hash,
    list_sequences,
    list_testbeds,
    load_sequence,
    load_testbed,
)
from cwbp_gym.robot import g1
from cwbp_gym.robot.layout import dataset_layout
from cwbp_gym.robot.mujoco_model import build_mujoco_model, standing_qpos
from cwbp_gym.robot.state import mj_to_pin_qpos

__all__ = ["DEV_NAME", "dev_layout", "standing_plan", "write_dev_dataset"]

DEV_NAME = "cwbp-g1-dev-v1"


def dev_layout(locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS) -> RobotLayout:
    """The G1's dataset layout (`cwbp_gym.robot.layout.dataset_layout`)."""
    return dataset_layout(locked)


def standing_plan(
    *,
    testbed: str,
    sequence: str,
    knee_style: str,
    base_xy: tuple[float, float],
    ground_z: float = 0.0,
    duration: float = 4.0,
    rate: float = 100.0,
    model: mujoco.MjModel | None = None,
) -> Plan:
    """The standing posture held at ``base_xy`` [m] for ``duration`` [s], knots at ``rate``."""
    model = model or build_mujoco_model()
    qpos = standing_qpos(model, base_xy=base_xy, ground_z=ground_z)
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    T = round(duration * rate) + 1
    t = np.arange(T) / rate
    q = np.tile(mj_to_pin_qpos(qpos), (T, 1))
    weight = float(model.body_subtreemass[1] * -model.opt.gravity[2])  # [N]
    forces = {ee: np.zeros((T - 1, 6 if ee in g1.FOOT_FRAMES else 3)) for ee in g1.END_EFFECTORS}
    for ee in g1.FOOT_FRAMES:
        forces[ee][:, 2] = weight / 2.0
    refs = {}
    for name in g1.PLANNING_FRAMES:
        p = data.site(name).xpos.copy()
        refs[name] = FrameReference(
            control_points=np.tile(p, (1, 2, 1)), segment_times=np.array([0.0, t[-1]])
        )
    spec = json.dumps(
        {
            "generator": "cwbp_gym.envs.devdata.standing_plan",
            "testbed": testbed,
            "sequence": sequence,
            "knee_style": knee_style,
            "base_xy": [round(float(x), 9) for x in base_xy],
            "duration": duration,
            "rate": rate,
        },
        sort_keys=True,
    )
    digest = hashlib.sha256(spec.encode()).hexdigest()
    nan = float("nan")
    return Plan(
        job_id=digest[:16],
        spec_hash=digest,
        job_spec=spec,
        testbed=testbed,
        sequence=sequence,
        knee_style=knee_style,
        initial_base_xy=np.array(base_xy, dtype=float),
        seed=int(digest[:8], 16),
        plan_kind="synthetic",
        t=t,
        q=q,
        v=np.zeros((T, model.nv)),
        tau=np.zeros((T - 1, model.nu)),
        com=np.tile(data.subtree_com[1], (T, 1)),
        contact_forces=forces,
        phase_index=np.zeros(T, dtype=np.int16),
        active_contacts=np.array([[True, True, False, False]]),
        contact_normals=np.array([[[0.0, 0, 1], [0.0, 0, 1], [0.0, 0, 0], [0.0, 0, 0]]]),
        frame_refs=refs,
        feasibility=Feasibility(
            feasible=True,
            reason="",
            dynamics_defect=nan,
            max_penetration=0.0,
            joint_limit_violation=0.0,
            torque_limit_violation=0.0,
            friction_cone_violation=0.0,
        ),
    )


def write_dev_dataset(
    path: str | Path,
    *,
    testbeds: tuple[str, ...] | None = None,
    duration: float = 4.0,
    rate: float = 100.0,
    overwrite: bool = False,
) -> Path:
    """Standing plans for every sequence of every testbed, at the centre and two opposite
    corners of each spawn domain X_dom × Y_dom; returns the written path."""
    model = build_mujoco_model()
    plans, tb_hashes, seq_hashes = [], {}, {}
    for name in testbeds or tuple(list_testbeds()):
        tb = load_testbed(name)
        tb_hashes[name] = tb.definition_hash
        (x0, x1), (y0, y1) = tb.spawn.x, tb.spawn.y
        starts = [((x0 + x1) / 2, (y0 + y1) / 2), (x0, y0), (x1, y1)]
        for seq in list_sequences(name):
            seq_hashes[f"{name}/{seq}"] = definition_hash("sequence", seq)
            style = load_sequence(seq).knee_style
            plans += [
                standing_plan(
                    testbed=name,
                    sequence=seq,
                    knee_style=style,
                    base_xy=xy,
                    ground_z=tb.start.ground_z,
                    duration=duration,
                    rate=rate,
                    model=model,
                )
                for xy in starts
            ]
    meta = DatasetMeta(
        name=DEV_NAME,
        layout=dev_layout(),
        robot_model_hash=g1.model_hash(),
        planner_config={"generator": "cwbp_gym.envs.devdata", "duration": duration, "rate": rate},
        testbed_hashes=tb_hashes,
        sequence_hashes=seq_hashes,
        package_version=cwbp_gym.__version__,
        git_revision=git_revision(),
    )
    return write_dataset(path, meta, plans, overwrite=overwrite)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Write a development dataset of standing plans.")
    ap.add_argument("--out", type=Path, required=True, help="dataset file to write (.h5)")
    ap.add_argument("--duration", type=float, default=4.0, help="plan length [s] (default 4)")
    ap.add_argument("--testbeds", default=None, help="comma-separated testbeds (default: all)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing file")
    args = ap.parse_args(argv)
    tbs = tuple(args.testbeds.split(",")) if args.testbeds else None
    path = write_dev_dataset(
        args.out, testbeds=tbs, duration=args.duration, overwrite=args.overwrite
    )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
