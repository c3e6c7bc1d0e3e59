"""Quality of the Stage-3 IK reference (the seed and x_reg target of every CSQP pass): per
registry sequence, from the testbed's nominal start, at every knot, the largest distance
[cm] of a contact frame from its target while its phase holds it, the largest joint
deviation [rad] from the standing posture, the largest pelvis tilt [deg] from upright,
the largest distance [cm] of a tracked free frame from its guide, how far [cm] the
deepest collision pair (Stage 3's pairs, those exempt at a contact left out) is below
its margin, and the time [s] to build the problem and evaluate the reference at every
knot.

    .venv/bin/python benchmarks/bench_ik_reference.py [--nominal-weight W] [--pelvis-weight W]
        [--pelvis-pitch-weight W] [SEQUENCE ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import pinocchio as pin

from cwbp_gym.registry import list_sequences, load_sequence, load_testbed
from cwbp_gym.robot import g1
from cwbp_planner.guides.schedule import start_pose
from cwbp_planner.pipeline.baselines import build_guide
from cwbp_planner.pipeline.config import PipelineConfig
from cwbp_planner.pipeline.plan import stage3_problem
from cwbp_planner.stage3 import RobotContext, Stage3Config
from cwbp_planner.stage3.collision_residual import pair_distances
from cwbp_planner.stage3.problem import phase_index
from cwbp_planner.stage3.testbed import environment_obstacles, ik_collisions, stage3_phases


def reference_quality(sequence: str, s3: Stage3Config) -> dict[str, float]:
    seq = load_sequence(sequence)
    tb = load_testbed(seq.testbed)
    xy = np.asarray(tb.start.base_xy, float)
    guide = build_guide(tb, seq, xy, PipelineConfig(stage3=s3))
    q0, _ = start_pose(tb, xy)
    phases = stage3_phases(tb, seq, np.zeros(3))
    obstacles = environment_obstacles(tb)
    ctx = RobotContext.build(obstacles, tb.joint_limits)
    start = time.perf_counter()
    problem = stage3_problem(ctx, s3, q0, phases, guide, obstacles)
    m, data = ctx.model, ctx.model.createData()
    times = problem.knot_times(s3.dt)
    postures = [np.asarray(problem.state_reference(t))[: m.nq] for t in times]
    out = dict(contact=0.0, joint=0.0, tilt=0.0, turn=0.0, guide=0.0, depth=0.0)
    out["time"] = time.perf_counter() - start
    standing = g1.standing_joint_positions()
    bounds = ik_collisions(ctx, s3, phases)
    for t, q in zip(times, postures, strict=True):
        col = bounds(t)
        depth = float(np.max(col.lower - pair_distances(ctx, q, col.pair_ids)))
        out["depth"] = max(out["depth"], depth)
        pin.framesForwardKinematics(m, data, q)
        held = phases[phase_index(phases, t)].contacts
        for c in held:
            off = np.linalg.norm(data.oMf[m.getFrameId(c.frame)].translation - c.position)
            out["contact"] = max(out["contact"], off)
        out["joint"] = max(out["joint"], float(np.abs(q[7:] - standing).max()))
        rot = pin.Quaternion(q[3:7]).toRotationMatrix()
        out["tilt"] = max(out["tilt"], float(np.degrees(np.arccos(np.clip(rot[2, 2], -1, 1)))))
        turn = np.degrees(np.arctan2(rot[1, 0], rot[0, 0]) - tb.start.yaw)
        out["turn"] = max(out["turn"], float(abs((turn + 180.0) % 360.0 - 180.0)))
        refs, in_contact = problem.frame_reference(t), {c.frame for c in held}
        for f in problem.tracked_frames:
            if f not in in_contact:
                err = np.linalg.norm(data.oMf[m.getFrameId(f)].translation - np.asarray(refs[f]))
                out["guide"] = max(out["guide"], float(err))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequences", nargs="*", help="registry sequences (default: all)")
    parser.add_argument("--nominal-weight", type=float, default=Stage3Config().ik_nominal_weight)
    parser.add_argument("--pelvis-weight", type=float, default=Stage3Config().ik_pelvis_weight)
    parser.add_argument(
        "--pelvis-pitch-weight",
        type=float,
        default=Stage3Config().ik_pelvis_pitch_weight,
        help="the pelvis pull's weight on forward lean [1/rad^2] (default: --pelvis-weight)",
    )
    parser.add_argument("--refine-rounds", type=int, default=Stage3Config().reference_refine_rounds)
    args = parser.parse_args()
    s3 = dataclasses.replace(
        Stage3Config(),
        ik_nominal_weight=args.nominal_weight,
        ik_pelvis_weight=args.pelvis_weight,
        ik_pelvis_pitch_weight=args.pelvis_pitch_weight,
        reference_refine_rounds=args.refine_rounds,
    )
    print(
        f"ik_nominal_weight = {args.nominal_weight:g} /rad^2, "
        f"ik_pelvis_weight = {args.pelvis_weight:g} /rad^2, "
        f"ik_pelvis_pitch_weight = {args.pelvis_pitch_weight} /rad^2, "
        f"reference_refine_rounds = {args.refine_rounds}\n"
    )
    print(
        "| sequence | contact off [cm] | joint from standing [rad] | pelvis tilt [deg] "
        "| pelvis turn [deg] | guide error [cm] | pair below its margin [cm] | time [s] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name in args.sequences or list_sequences():
        r = reference_quality(name, s3)
        print(
            f"| {name} | {100 * r['contact']:.1f} | {r['joint']:.2f} | {r['tilt']:.0f} "
            f"| {r['turn']:.0f} | {100 * r['guide']:.1f} | {100 * r['depth']:.1f} "
            f"| {r['time']:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
