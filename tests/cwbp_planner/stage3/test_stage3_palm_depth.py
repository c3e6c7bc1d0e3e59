"""The held palm's depth bound: its Jacobian against finite differences, and its reading
against the check's coal measure of the same hand box in the same wall."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
crocoddyl = pytest.importorskip("crocoddyl")

from cwbp_gym.registry import load_sequence, load_testbed  # noqa: E402
from cwbp_planner.guides.schedule import start_pose  # noqa: E402
from cwbp_planner.stage3 import RobotContext, Stage3Config, Stage3Phase, Stage3Problem  # noqa: E402
from cwbp_planner.stage3.feasibility import check_plan  # noqa: E402
from cwbp_planner.stage3.palm_depth import ResidualModelPalmDepth, palm_face_corners  # noqa: E402
from cwbp_planner.stage3.problem import knot_model  # noqa: E402
from cwbp_planner.stage3.reference import BoundaryContacts, boundary_posture  # noqa: E402
from cwbp_planner.stage3.testbed import environment_obstacles, stage3_phases  # noqa: E402


@pytest.fixture(scope="module")
def jamb():
    """hole_step_over's robot context, the first Stage-3 phase holding the left palm, that
    contact, and the start posture."""
    seq = load_sequence("hole_step_over")
    tb = load_testbed(seq.testbed)
    ctx = RobotContext.build(environment_obstacles(tb))
    phases = stage3_phases(tb, seq, np.zeros(3))
    phase = next(p for p in phases if any(c.frame == "left_palm" for c in p.contacts))
    palm = next(c for c in phase.contacts if c.frame == "left_palm")
    q0, _ = start_pose(tb, np.asarray(tb.start.base_xy, float))
    return ctx, phase, palm, q0


def _residual_at(ctx, residual, x):
    data = residual.createData(crocoddyl.DataCollectorMultibody(ctx.model.createData()))
    q = x[: ctx.model.nq]
    pin.computeJointJacobians(ctx.model, data.pinocchio, q)
    pin.framesForwardKinematics(ctx.model, data.pinocchio, q)
    residual.calc(data, x)
    residual.calcDiff(data, x)
    return data.r.copy(), data.Rx.copy()


def test_the_depth_jacobian_matches_finite_differences(jamb):
    ctx, _, palm, q0 = jamb
    fid = ctx.model.getFrameId("left_palm")
    residual = ResidualModelPalmDepth(
        ctx.state,
        fid,
        palm_face_corners("left_palm"),
        palm.position,
        palm.rotation[:, 2],
        ctx.actuation.nu,
    )
    rng = np.random.default_rng(3)
    q = pin.integrate(ctx.model, q0, 0.3 * rng.standard_normal(ctx.model.nv))
    x = np.concatenate([q, np.zeros(ctx.model.nv)])
    r0, rx = _residual_at(ctx, residual, x)
    eps = 1e-6
    fd = np.zeros_like(rx)
    for k in range(ctx.state.ndx):
        dx = np.zeros(ctx.state.ndx)
        dx[k] = eps
        fd[:, k] = (_residual_at(ctx, residual, ctx.state.integrate(x, dx))[0] - r0) / eps
    np.testing.assert_allclose(rx, fd, atol=1e-5)
    assert np.abs(rx[:, : ctx.model.nv]).max() > 0.1  # the arm moves the corners


@pytest.mark.parametrize(
    ("tilt_deg", "offset"), [(0.0, 0.0), (0.0, -0.005), (15.0, 0.0), (3.0, -0.005)]
)
def test_the_depth_bound_reads_the_checks_hand_depth(jamb, tilt_deg, offset):
    """A held palm turned ``tilt_deg`` about its surface's x axis and moved ``offset`` [m]
    along the surface normal (IK): the knot's depth rows are the heights of the palm
    face's corners above the wall, the deepest of which is the depth the check measures
    with coal (2.2 cm at 15°; the offset alone when flush)."""
    ctx, phase, palm, q0 = jamb
    angle = np.radians(tilt_deg)
    target = palm.position + offset * palm.rotation[:, 2]
    held = {c.frame: (c.position, c.rotation) for c in phase.contacts}
    held["left_palm"] = (target, palm.rotation @ pin.rpy.rpyToMatrix(angle, 0.0, 0.0))
    q, _ = boundary_posture(ctx.model, q0, BoundaryContacts(held=held), {})
    x = np.concatenate([q, np.zeros(ctx.model.nv)])

    cfg = dataclasses.replace(Stage3Config(), palm_depth_max=0.008)
    problem = Stage3Problem(
        phases=(Stage3Phase(duration=0.2, contacts=phase.contacts),),
        x0=x,
        frame_reference=lambda t: {},
        state_reference=lambda t: x,
        tracked_frames=(),
    )
    knot = knot_model(ctx, cfg, problem, 0.1)
    data = knot.createData()
    knot.calc(data, x, np.zeros(ctx.actuation.nu))
    knot.calcDiff(data, x, np.zeros(ctx.actuation.nu))
    rows = data.differential.constraints.constraints["left_palm_depth"].residual.Rx
    assert np.isfinite(rows).all() and np.abs(rows).max() > 0.1
    bound = knot.differential.constraints.constraints["left_palm_depth"].constraint
    heights = data.differential.constraints.constraints["left_palm_depth"].residual.r
    np.testing.assert_allclose(bound.lb, -0.008)

    ts = problem.knot_times(cfg.dt)
    xs, us = np.stack([x] * len(ts)), np.zeros((len(ts) - 1, ctx.actuation.nu))
    report = check_plan(ctx, problem, ts, xs, us, gains=cfg.contact_gains, dt=cfg.dt)
    assert max(0.0, -heights.min()) == pytest.approx(report.hand_depth, abs=1.5e-3)
    if tilt_deg == 0.0:  # flush: every corner at the palm point's height
        np.testing.assert_allclose(heights, offset, atol=2e-3)
    else:  # tipped: the corners spread about the palm point's height
        assert np.ptp(heights) > 1.5 * np.radians(tilt_deg) * 0.0537
    assert (report.hand_depth > 0.01) == (tilt_deg >= 15.0)
