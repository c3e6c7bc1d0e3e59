"""The testbed's joint-limit overrides reach Stage 3's model and `validate`'s recheck (the
tilted stairs widen the ankle roll to ±36°, paper §V; the URDF's is ±15°)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cwbp_gym.dataset import load_dataset
from cwbp_gym.registry import load_testbed
from cwbp_gym.robot.pinocchio_model import build_pinocchio_model
from cwbp_planner.build.tools import recompute
from cwbp_planner.stage3 import RobotContext, Stage3Config
from cwbp_planner.stage3.testbed import environment_obstacles

ANKLE = "left_ankle_roll_joint"


def _iq(model, joint: str) -> int:
    return model.joints[model.getJointId(joint)].idx_q


def test_stage3_model_and_its_limit_constraint_take_the_testbeds_limits():
    from cwbp_planner.pipeline.plan import stage3_inputs
    from cwbp_planner.stage3.problem import Stage3Problem, knot_model

    tb = load_testbed("TiltedStairs")
    lo, hi = tb.joint_limits[ANKLE]
    stock = build_pinocchio_model()
    assert stock.upperPositionLimit[_iq(stock, ANKLE)] < 0.3 < hi  # the override widens it
    ctx = RobotContext.build(environment_obstacles(tb), tb.joint_limits)
    m = ctx.model
    assert m.lowerPositionLimit[_iq(m, ANKLE)] == pytest.approx(lo)
    assert m.upperPositionLimit[_iq(m, ANKLE)] == pytest.approx(hi)
    knee = "left_knee_joint"  # joints the testbed does not name keep the URDF's limits
    assert m.upperPositionLimit[_iq(m, knee)] == stock.upperPositionLimit[_iq(stock, knee)]

    # The hard joint-limit constraint of a Stage-3 knot bounds the ankle by the override.
    from cwbp_gym.registry import load_sequence

    seq = load_sequence("tilted_stairs_opposing_hand_foot")
    q0, phases, obstacles = stage3_inputs(tb, seq, tb.start.base_xy)
    x0 = np.concatenate([q0, np.zeros(m.nv)])
    problem = Stage3Problem(
        phases=phases,
        x0=x0,
        frame_reference=lambda t: {},
        state_reference=lambda t: x0,
        obstacles=obstacles,
        tracked_frames=(),
    )
    model = knot_model(ctx, Stage3Config(), problem, 1.0)
    limits = model.differential.constraints.constraints.todict()["joint_limits"].constraint
    iv = m.joints[m.getJointId(ANKLE)].idx_v  # state-tangent row of the joint position
    ub, lb = np.asarray(limits.ub), np.asarray(limits.lb)
    row = iv if ub.size == 2 * m.nv else iv - 6
    assert ub[row] == pytest.approx(hi) and lb[row] == pytest.approx(lo)


@pytest.fixture(scope="module")
def v4():
    return load_dataset("cwbp-g1-v4", feasible=None)


def _with_ankle(plan, meta, value: float):
    """``plan`` with every joint inside the URDF limits and the left ankle roll at
    ``value`` [rad] at one knot."""
    lim = np.asarray(meta.layout.joint_position_limits)
    q = plan.q.copy()
    q[:, 7:] = np.clip(q[:, 7:], lim[:, 0] + 1e-3, lim[:, 1] - 1e-3)
    q[len(q) // 2, 7 + meta.layout.joint_names.index(ANKLE)] = value
    return dataclasses.replace(plan, q=q)


def test_validate_checks_joint_limits_with_the_testbeds_overrides(v4):
    stairs = next(p for p in v4.plans if p.testbed == "TiltedStairs")
    hole = next(p for p in v4.plans if p.testbed == "Hole")
    # 0.5 rad: beyond the URDF's 0.26 rad, inside the stairs' 0.63 rad.
    assert recompute(_with_ankle(stairs, v4.meta, 0.5), v4.meta)["joint_limit_violation"] == 0
    got = recompute(_with_ankle(hole, v4.meta, 0.5), v4.meta)["joint_limit_violation"]
    urdf = v4.meta.layout.joint_position_limits[v4.meta.layout.joint_names.index(ANKLE)][1]
    assert got == pytest.approx(0.5 - urdf)
    # Beyond the override the stairs plan violates it by the excess.
    over = recompute(_with_ankle(stairs, v4.meta, 0.7), v4.meta)["joint_limit_violation"]
    assert over == pytest.approx(0.7 - load_testbed("TiltedStairs").joint_limits[ANKLE][1])


def test_a_plan_of_another_testbed_definition_is_not_rechecked_for_limits(v4):
    plan = next(p for p in v4.plans if p.testbed == "TiltedStairs")
    spec = plan.job_spec.replace(plan.job_spec.split('"testbed_hash":"')[1][:8], "00000000")
    other = dataclasses.replace(plan, job_spec=spec)
    assert "joint_limit_violation" not in recompute(other, v4.meta)


def test_the_dynamics_hook_takes_each_plans_own_contact_gains(v4):
    """A merged file's meta keeps its sources' configurations side by side; the hook
    recomputes a plan's defect with the gains of its own job spec, not a default."""
    from cwbp_planner.pipeline.job import dynamics_defect

    plan = next(p for p in v4.plans if p.feasibility.feasible)
    merged = dataclasses.replace(v4.meta, planner_config={"merged": [v4.meta.planner_config]})
    got = dynamics_defect(plan, merged)
    assert got == pytest.approx(plan.feasibility.dynamics_defect, rel=1e-3, abs=1e-6)
    assert got < 1e-3
