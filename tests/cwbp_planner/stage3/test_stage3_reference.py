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


def _reference(sequence: str, nominal_weight: float):
    seq = load_sequence(sequence)
    tb = load_testbed(seq.testbed)
    xy = np.asarray(tb.start.base_xy, float)
    s3 = dataclasses.replace(Stage3Config(), ik_nominal_weight=nominal_weight)
    guide = build_guide(tb, seq, xy, PipelineConfig(stage3=s3))
    q0, _ = start_pose(tb, xy)
    phases = stage3_phases(tb, seq, np.zeros(3))
    obstacles = environment_obstacles(tb)
    ctx = RobotContext.build(obstacles)
    problem = stage3_problem(ctx, s3, q0, phases, guide, obstacles)
    return ctx, problem, problem.knot_times(s3.dt)


@pytest.fixture(scope="module")
def hole_step_on():
    return _reference("hole_step_on", Stage3Config().ik_nominal_weight)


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
