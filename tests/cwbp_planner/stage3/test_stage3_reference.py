"""The Stage-3 IK reference of a registry sequence (the seed and x_reg target): every
contact on its target at every knot, and the joints kept near the standing posture."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
pytest.importorskip("crocoddyl")

from cwbp_gym.registry import load_sequence, load_testbed  # noqa: E402
from cwbp_gym.robot import g1  # noqa: E402
from cwbp_planner.guides.schedule import start_pose  # noqa: E402
from cwbp_planner.pipeline.baselines import build_guide  # noqa: E402
from cwbp_planner.pipeline.config import PipelineConfig  # noqa: E402
from cwbp_planner.pipeline.plan import stage3_problem  # noqa: E402
from cwbp_planner.stage3 import RobotContext, Stage3Config  # noqa: E402
from cwbp_planner.stage3.problem import phase_index  # noqa: E402
from cwbp_planner.stage3.testbed import environment_obstacles, stage3_phases  # noqa: E402


def _reference(
    sequence: str, nominal_weight: float, pelvis_weight: float | None = None, method: str = "trf"
):
    seq = load_sequence(sequence)
    tb = load_testbed(seq.testbed)
    xy = np.asarray(tb.start.base_xy, float)
    s3 = dataclasses.replace(Stage3Config(), ik_nominal_weight=nominal_weight, ik_method=method)
    if pelvis_weight is not None:
        s3 = dataclasses.replace(s3, ik_pelvis_weight=pelvis_weight)
    guide = build_guide(tb, seq, xy, PipelineConfig(stage3=s3))
    q0, _ = start_pose(tb, xy)
    phases = stage3_phases(tb, seq, np.zeros(3))
    obstacles = environment_obstacles(tb)
    ctx = RobotContext.build(obstacles, tb.joint_limits)
    problem = stage3_problem(ctx, s3, q0, phases, guide, obstacles)
    return ctx, problem, problem.knot_times(s3.dt)


def _deepest_below_bound(ctx, problem, times) -> float:
    """Smallest ``d - bound`` [m] over Stage 3's IK collision pairs at every knot."""
    from cwbp_planner.stage3.collision_residual import pair_distances
    from cwbp_planner.stage3.testbed import ik_collisions

    bounds = ik_collisions(ctx, Stage3Config(), problem.phases)
    worst = np.inf
    for t in times:
        col = bounds(t)
        q = np.asarray(problem.state_reference(t))[: ctx.model.nq]
        worst = min(worst, float(np.min(pair_distances(ctx, q, col.pair_ids) - col.lower)))
    return worst


@pytest.fixture(scope="module")
def hole_step_on():
    return _reference("hole_step_on", Stage3Config().ik_nominal_weight)


@pytest.fixture(scope="module")
def hole_step_on_dls():
    """The reference of the damped least-squares IK (``ik_method="dls"``)."""
    return _reference("hole_step_on", Stage3Config().ik_nominal_weight, method="dls")


def test_every_knot_holds_its_phases_contacts(hole_step_on):
    # hole_step_on lands the left foot at 9 s while the right foot and palm let go; the
    # keys 0.5 s apart were joined with that foot 65 cm off the floor.
    ctx, problem, times = hole_step_on
    m, data = ctx.model, ctx.model.createData()
    worst = 0.0
    for t in times:
        q = np.asarray(problem.state_reference(t))[: m.nq]
        pin.framesForwardKinematics(m, data, q)
        for c in problem.phases[phase_index(problem.phases, t)].contacts:
            placement = data.oMf[m.getFrameId(c.frame)]
            worst = max(worst, float(np.linalg.norm(placement.translation - c.position)))
            normal = np.asarray(c.rotation)[:, 2]
            assert placement.rotation[:, 2] @ normal > np.cos(np.radians(2.0)), (c.frame, t)
    assert worst < 2e-3


def test_the_reference_stays_within_the_joint_limits_and_near_standing(hole_step_on):
    ctx, problem, times = hole_step_on
    m = ctx.model
    q = np.array([np.asarray(problem.state_reference(t))[: m.nq] for t in times])
    assert (q[:, 7:] >= m.lowerPositionLimit[7:] - 1e-9).all()
    assert (q[:, 7:] <= m.upperPositionLimit[7:] + 1e-9).all()
    # Without the pull the warm-started IK drifted: a hip yaw of -2.76 rad (its limit) and
    # the pelvis tilted 88 degrees; with it no joint strays 2.5 rad from standing.
    deviation = np.abs(q[:, 7:] - g1.standing_joint_positions()).max()
    assert deviation < 2.5


def test_every_knot_keeps_its_collision_bounds(hole_step_on):
    # Keys 0.5 s apart were collision-free, but the curve between them, once moved onto
    # its contacts, put the head 12 cm into the header at 7.2 s.
    worst = _deepest_below_bound(*hole_step_on)
    assert worst > -0.01, f"a pair {-100 * worst:.1f} cm below its bound"


@pytest.mark.parametrize("iterations", [20, 21])
def test_collision_rows_do_not_cycle(hole_step_on_dls, iterations):
    # A posture drawn (1/rad²) towards one whose right hand is 6.7 cm inside its wall
    # ends outside it whatever the iteration count: with rows only for the pairs below
    # their bound, each full step pushed the hand out, dropped its row, and the next
    # pulled it back in, so the result alternated with the count's parity.
    from cwbp_planner.stage3.collision_residual import pair_distances
    from cwbp_planner.stage3.reference import IKTask, held_targets, solve_ik
    from cwbp_planner.stage3.testbed import ik_collisions

    ctx, problem, _ = hole_step_on_dls
    m = ctx.model
    t = 2.8  # the feet held; the right palm reaches for its jamb at 3 s
    col = ik_collisions(ctx, Stage3Config(), problem.phases)(t)
    q = np.asarray(problem.state_reference(t))[: m.nq].copy()
    q[m.getJointId("right_shoulder_pitch_joint") + 5] -= 0.6  # q index of a 1-DoF joint
    start = float(np.min(pair_distances(ctx, q, col.pair_ids) - col.lower))
    held = held_targets(problem.phases[phase_index(problem.phases, t)].contacts)
    task = IKTask(
        positions={f: p for f, (p, _) in held.items()},
        position_weights={f: 1e4 for f in held},
        rotations={f: r for f, (_, r) in held.items()},
        rotation_weight=1e4,
        nominal=q[7:].copy(),
        nominal_weight=1.0,
    )
    solved, _ = solve_ik(m, q, task, iterations=iterations, collisions=col)
    end = float(np.min(pair_distances(ctx, solved, col.pair_ids) - col.lower))
    assert start < -0.05
    assert end > -col.buffer, f"{-100 * end:.1f} cm below a bound after {iterations} iterations"


def test_the_pelvis_stays_upright_at_the_feet_heading(hole_step_on):
    # Nothing held the pelvis: the hip yaw joints (±157°) let the keys turn it 57° off the
    # feet's heading and lean it 50° (hole_step_on, ik_pelvis_weight 0).
    _, problem, times = hole_step_on
    tilt = turn = 0.0
    for t in times:
        rot = pin.Quaternion(np.asarray(problem.state_reference(t))[3:7]).toRotationMatrix()
        tilt = max(tilt, float(np.degrees(np.arccos(np.clip(rot[2, 2], -1.0, 1.0)))))
        turn = max(turn, abs(float(np.degrees(np.arctan2(rot[1, 0], rot[0, 0])))))
    assert tilt < 30.0 and turn < 30.0, (tilt, turn)


def test_a_projection_the_ik_cannot_clear_starts_again_from_its_keys():
    # Between two clear keys of obstructed_left_step (its keys solved without the pelvis
    # pull) the geodesic passed a leg through the sill too deep for the projection's IK
    # from there: 12.1 cm below its bound. Started again from the keys about that time,
    # every knot is within 1 cm.
    reference = _reference("obstructed_left_step", Stage3Config().ik_nominal_weight, 0.0)
    worst = _deepest_below_bound(*reference)
    assert worst > -0.01, f"a pair {-100 * worst:.1f} cm below its bound"


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_the_pelvis_pitch_weight_frees_only_the_lean_about_the_heading(yaw):
    # A pelvis pull alone on a pelvis leaned 0.4 rad forward and rolled 0.3 rad about a
    # heading `yaw`: at the full weight both go; with the pitch weight 0 the roll and the
    # heading still go and the forward lean stays.
    from cwbp_gym.robot.pinocchio_model import build_pinocchio_model
    from cwbp_planner.stage3.reference import IKTask, solve_ik

    m = build_pinocchio_model()
    heading = pin.utils.rpyToMatrix(0.0, 0.0, yaw)
    q = pin.neutral(m)
    start = heading @ pin.utils.rpyToMatrix(0.3, 0.4, 0.2)  # roll, pitch, extra turn
    q[3:7] = pin.Quaternion(start).coeffs()

    def lean(pitch_weight):
        task = IKTask(
            positions={},
            position_weights={},
            rotations={},
            pelvis_rotation=heading,
            pelvis_weight=30.0,
            pelvis_pitch_weight=pitch_weight,
        )
        solved, _ = solve_ik(m, q, task)
        rel = heading.T @ pin.Quaternion(solved[3:7]).toRotationMatrix()
        return pin.log3(rel)  # about the heading's (forward, lateral, up) axes [rad]

    full, free = lean(None), lean(0.0)
    assert np.abs(full).max() < 1e-3, full
    assert abs(free[0]) < 1e-3 and abs(free[2]) < 1e-3, free
    assert abs(free[1]) > 0.3, free


def test_a_key_from_its_best_start_brings_a_stranded_swing_foot_to_its_guide():
    # hole_step_over from (-0.0396, +0.0459): the chained key at 8.5 s holds its contacts
    # and bounds with the right foot ~47 cm behind its guide (still behind the bulkhead);
    # solved from its best start, that key has the foot near the guide and a lower IK
    # residual, its contacts and bounds still held.
    from cwbp_planner.pipeline.plan import stage3_inputs
    from cwbp_planner.stage3.reference import (
        BoundaryContacts,
        _key_violation,
        held_targets,
        key_posture,
        schedule_reference,
    )
    from cwbp_planner.stage3.testbed import ik_collisions

    seq = load_sequence("hole_step_over")
    tb = load_testbed(seq.testbed)
    xy = np.array([-0.0396, 0.0459])
    s3 = Stage3Config()
    guide = build_guide(tb, seq, xy, PipelineConfig(stage3=s3))
    q0, phases, obstacles = stage3_inputs(tb, seq, xy)
    ctx = RobotContext.build(obstacles, tb.joint_limits)
    m, data = ctx.model, ctx.model.createData()
    col = ik_collisions(ctx, s3, phases)
    weights = dict(
        com_weight_braced=s3.ik_com_weight_braced,
        nominal_weight=s3.ik_nominal_weight,
        pelvis_weight=s3.ik_pelvis_weight,
    )
    _, keys, _ = schedule_reference(
        m, q0, phases, guide.positions, collisions=col, smooth=False, refine_rounds=0, **weights
    )
    times = [0.0]
    for i, ph in enumerate(phases):  # the keys' times, as schedule_reference places them
        start, n = sum(p.duration for p in phases[:i]), max(2, round(ph.duration / 0.5))
        times += [start + ph.duration * j / n for j in range(1, n)] + [start + ph.duration]
    k = int(np.argmin(np.abs(np.asarray(times) - 8.5)))
    t, before = times[k], keys[k - 1]
    contacts = BoundaryContacts(held=held_targets(phases[phase_index(phases, t)].contacts))
    foot = m.getFrameId("right_foot")

    def solved(best: bool):
        q, err = key_posture(
            m, before, contacts, guide.positions(t), collisions=col(t), best_start=best, **weights
        )
        pin.framesForwardKinematics(m, data, q)
        off = np.linalg.norm(data.oMf[foot].translation - guide.positions(t)["right_foot"])
        return q, err, off

    q_first, err_first, off_first = solved(False)
    q_best, err_best, off_best = solved(True)
    assert np.allclose(q_first, keys[k])  # the shipped key, reproduced
    assert off_first > 0.3 and off_best < 0.1, (off_first, off_best)
    assert err_best < err_first
    assert _key_violation(m, q_best, contacts, col(t)) <= 0.01


def test_the_trf_residual_jacobian_matches_finite_differences(hole_step_on):
    # Every row kind of the IK task (held positions, foot rotations, palm normals, pelvis
    # pull, nominal pull, CoM) and the collision hinge rows, differentiated along the
    # tangent at a posture away from the base (base and joints moved).
    from cwbp_planner.stage3.reference import IKTask, TangentResidual, held_targets
    from cwbp_planner.stage3.testbed import ik_collisions

    ctx, problem, _ = hole_step_on
    m = ctx.model
    t = 4.5  # left foot and both palms held; the right foot swings
    base = np.asarray(problem.state_reference(t))[: m.nq]
    held = held_targets(problem.phases[phase_index(problem.phases, t)].contacts)
    task = IKTask(
        positions={**{f: p + 0.03 for f, (p, _) in held.items()}, "right_foot": base[:3]},
        position_weights={f: 1e4 for f in held},
        rotations={f: r for f, (_, r) in held.items() if f in g1.FOOT_FRAMES},
        normals={f: r[:, 2] for f, (_, r) in held.items() if f in g1.PALM_FRAMES},
        com_xy=base[:2] + 0.05,
        nominal=g1.standing_joint_positions(),
        nominal_weight=0.5,
        pelvis_rotation=pin.utils.rpyToMatrix(0.0, 0.0, 0.3),
        pelvis_weight=30.0,
        pelvis_pitch_weight=3.0,
    )
    col = ik_collisions(ctx, Stage3Config(), problem.phases)(t)
    residual = TangentResidual(m, base, task, col, np.arange(len(col.pair_ids)))
    z = np.random.default_rng(3).normal(0.0, 0.05, m.nv)
    _, jac, _ = residual.evaluate(z)
    assert np.count_nonzero(np.abs(jac[-len(col.pair_ids) :]).sum(axis=1)) > 0  # a pair binds
    eps, fd = 1e-6, np.zeros_like(jac)
    for i in range(m.nv):
        step = np.zeros(m.nv)
        step[i] = eps
        fd[:, i] = (residual.evaluate(z + step)[0] - residual.evaluate(z - step)[0]) / (2 * eps)
    scale = np.abs(jac).max(axis=1, keepdims=True) + 1.0
    assert np.abs((fd - jac) / scale).max() < 1e-4


def test_trf_holds_the_four_contacts_of_the_tilted_stairs_9s_key():
    # At 9 s the left foot (left step), right foot (right step) and both palms (walls)
    # are held at once. From standing under the torso guide the damped loop stalls with
    # contacts 3.5-12.9 cm off; the trust-region solve holds each within 1.5 cm, its
    # joints within their limits and every pair within 2 cm of its bound (the contacts
    # outweigh the bounds).
    from cwbp_planner.pipeline.plan import stage3_inputs
    from cwbp_planner.stage3.reference import (
        BoundaryContacts,
        _clearance,
        boundary_posture,
        held_targets,
        standing_under_guide,
    )
    from cwbp_planner.stage3.testbed import ik_collisions

    seq = load_sequence("tilted_stairs_opposing_hand_foot")
    tb = load_testbed(seq.testbed)
    xy = np.asarray(tb.start.base_xy, float)
    s3 = Stage3Config()
    guide = build_guide(tb, seq, xy, PipelineConfig(stage3=s3))
    q0, phases, obstacles = stage3_inputs(tb, seq, xy)
    ctx = RobotContext.build(obstacles, tb.joint_limits)
    m, data = ctx.model, ctx.model.createData()
    t = 9.0
    held = {**held_targets(phases[2].contacts), **held_targets(phases[3].contacts)}
    assert len(held) == 4
    col = ik_collisions(ctx, s3, phases)(t)
    start = standing_under_guide(m, q0, guide.positions(t))
    q, _ = boundary_posture(
        m,
        start,
        BoundaryContacts(held=held, support=()),
        guide.positions(t),
        com_weight_braced=s3.ik_com_weight_braced,
        nominal_weight=s3.ik_nominal_weight,
        pelvis_weight=s3.ik_pelvis_weight,
        collisions=col,
        method="trf",
    )
    pin.framesForwardKinematics(m, data, q)
    offsets = {
        f: np.linalg.norm(data.oMf[m.getFrameId(f)].translation - p) for f, (p, _) in held.items()
    }
    assert max(offsets.values()) < 0.015, offsets
    assert np.all(q[7:] >= m.lowerPositionLimit[7:]) and np.all(q[7:] <= m.upperPositionLimit[7:])
    assert _clearance(m, data, col, q) > -0.02
