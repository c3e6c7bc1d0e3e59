"""Palm contacts a hand can make: at every palm target of the registry's sequences, the
IK posture of its phase puts the hand box flush on the surface (touching within 2 mm,
nowhere deeper than 5 mm); a hand left inside a wall after its release is infeasible."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
pytest.importorskip("crocoddyl")

from cwbp_gym.registry import list_sequences, load_sequence, load_testbed  # noqa: E402
from cwbp_gym.robot import g1  # noqa: E402
from cwbp_planner.guides.schedule import start_pose  # noqa: E402
from cwbp_planner.stage3 import RobotContext, Stage3Config  # noqa: E402
from cwbp_planner.stage3.collision_residual import pair_distances  # noqa: E402
from cwbp_planner.stage3.reference import BoundaryContacts, boundary_posture  # noqa: E402
from cwbp_planner.stage3.testbed import environment_obstacles, stage3_phases  # noqa: E402

HAND = {"left_palm": "left_hand", "right_palm": "right_hand"}


def _palm_phases():
    """(sequence, phase index) of every phase holding a palm, the first of each target."""
    out, seen = [], set()
    for name in list_sequences():
        seq = load_sequence(name)
        for i, phase in enumerate(seq.phases):
            key = tuple(
                (c.frame, tuple(c.position)) for c in phase.contacts if c.frame in g1.PALM_FRAMES
            )
            if key and (name, key) not in seen:
                seen.add((name, key))
                out.append((name, i))
    return out


@pytest.fixture(scope="module")
def contexts():
    return {}


@pytest.mark.parametrize(("sequence", "index"), _palm_phases())
def test_ik_puts_the_hand_box_flush_on_its_surface(contexts, sequence, index):
    seq = load_sequence(sequence)
    tb = load_testbed(seq.testbed)
    if seq.testbed not in contexts:
        contexts[seq.testbed] = RobotContext.build(environment_obstacles(tb))
    ctx = contexts[seq.testbed]
    q0, _ = start_pose(tb, np.asarray(tb.start.base_xy, float))
    phase = stage3_phases(tb, seq, np.zeros(3))[index]
    held = {c.frame: (c.position, c.rotation) for c in phase.contacts}
    q, _ = boundary_posture(ctx.model, q0, BoundaryContacts(held=held), {})
    data = ctx.model.createData()
    pin.framesForwardKinematics(ctx.model, data, q)
    pairs = {(prim, obs): pid for pid, prim, obs in ctx.env_pairs}
    for c in phase.contacts:
        if c.frame not in g1.PALM_FRAMES:
            continue
        placed = data.oMf[ctx.model.getFrameId(c.frame)]
        assert np.linalg.norm(placed.translation - c.position) < 2e-3, c.frame
        d = pair_distances(ctx, q, [pairs[(HAND[c.frame], c.obstacle)]])[0]
        assert -5e-3 <= d <= 2e-3, f"{c.frame} on {c.surface}: hand box at {d * 100:.2f} cm"
        tilt = np.degrees(np.arccos(np.clip(placed.rotation[:, 2] @ c.rotation[:, 2], -1, 1)))
        assert tilt < 2.0, f"{c.frame}: palm normal {tilt:.1f} deg off the surface's"


def _left_palm_on_its_jamb():
    """hole_step_over's robot context, Stage-3 phases, the index of the first phase that
    holds the left palm, that contact, and the start posture."""
    seq = load_sequence("hole_step_over")
    tb = load_testbed(seq.testbed)
    ctx = RobotContext.build(environment_obstacles(tb))
    phases = stage3_phases(tb, seq, np.zeros(3))
    i = next(i for i, p in enumerate(phases) if any(c.frame == "left_palm" for c in p.contacts))
    palm = next(c for c in phases[i].contacts if c.frame == "left_palm")
    q0, _ = start_pose(tb, np.asarray(tb.start.base_xy, float))
    return ctx, phases, i, palm, q0


def test_hand_inside_a_wall_after_its_release_is_infeasible():
    """A plan whose hand box is 5 cm inside the wall 0.5 s after the palm lets go of the
    jamb fails the check with the penetration as its reason, measured at those knots."""
    ctx, phases, i, palm, q0 = _left_palm_on_its_jamb()
    # The palm target 5 cm inside the wall along the jamb's normal.
    deep = dataclasses.replace(palm, position=palm.position - 0.05 * palm.rotation[:, 2])
    held = {c.frame: (c.position, c.rotation) for c in phases[i].contacts if c is not palm}
    q, _ = boundary_posture(
        ctx.model,
        q0,
        BoundaryContacts(held={**held, "left_palm": (deep.position, deep.rotation)}),
        {},
    )
    pairs = {(prim, obs): pid for pid, prim, obs in ctx.env_pairs}
    depth = -pair_distances(ctx, q, [pairs[("left_hand", palm.obstacle)]])[0]
    assert depth == pytest.approx(0.05, abs=5e-3)

    from cwbp_planner.stage3 import Stage3Phase, Stage3Problem
    from cwbp_planner.stage3.feasibility import check_plan

    cfg = Stage3Config()
    feet = tuple(c for c in phases[i].contacts if c.frame in g1.FOOT_FRAMES)
    x = np.concatenate([q, np.zeros(ctx.model.nv)])
    problem = Stage3Problem(
        phases=(
            Stage3Phase(duration=0.5, contacts=(*feet, deep)),
            Stage3Phase(duration=0.5, contacts=feet),
        ),
        x0=x,
        frame_reference=lambda t: {},
        state_reference=lambda t: x,
        tracked_frames=(),
    )
    ts = problem.knot_times(cfg.dt)
    xs, us = np.stack([x] * len(ts)), np.zeros((len(ts) - 1, ctx.actuation.nu))
    report = check_plan(ctx, problem, ts, xs, us, gains=cfg.contact_gains, dt=cfg.dt)
    assert not report.feasible and "penetration" in report.reason
    released = ts >= 1.0 - 1e-9  # 0.5 s after the release
    assert report.min_distance[released].max() <= -depth + 1e-9
    assert report.max_penetration >= depth


def _tilted(rotation: np.ndarray, angle: float) -> np.ndarray:
    """``rotation`` turned by ``angle`` [rad] about its own x axis."""
    return rotation @ pin.rpy.rpyToMatrix(angle, 0.0, 0.0)


@pytest.mark.parametrize("tilt_deg", [0.0, 15.0])
def test_a_tilted_held_palm_is_bounded_in_the_ocp_and_infeasible_in_the_check(tilt_deg):
    """A held palm turned ``tilt_deg`` about its surface's x axis (IK with the tilted
    normal, the contact point kept): the knot's tilt constraint reads that angle and
    bounds each of its rows at ``palm_tilt_max``; the check measures the hand box's depth in
    the jamb (the deepest corner of its palm face, 2.2 cm) and rejects it above 1 cm, and
    a flush palm's box at ~0."""
    from cwbp_planner.stage3 import Stage3Phase, Stage3Problem
    from cwbp_planner.stage3.feasibility import HAND_DEPTH_TOL, check_plan
    from cwbp_planner.stage3.problem import knot_model

    ctx, phases, i, palm, q0 = _left_palm_on_its_jamb()
    angle = np.radians(tilt_deg)
    held = {c.frame: (c.position, c.rotation) for c in phases[i].contacts}
    held["left_palm"] = (palm.position, _tilted(palm.rotation, angle))
    q, _ = boundary_posture(ctx.model, q0, BoundaryContacts(held=held), {})
    x = np.concatenate([q, np.zeros(ctx.model.nv)])

    cfg = Stage3Config()
    problem = Stage3Problem(
        phases=(Stage3Phase(duration=0.2, contacts=phases[i].contacts),),
        x0=x,
        frame_reference=lambda t: {},
        state_reference=lambda t: x,
        tracked_frames=(),
    )
    knot = knot_model(ctx, cfg, problem, 0.1)
    data = knot.createData()
    knot.calc(data, x, np.zeros(ctx.actuation.nu))
    tilt = knot.differential.constraints.constraints["left_palm_tilt"].constraint
    r = data.differential.constraints.constraints["left_palm_tilt"].residual.r
    # The palm is free to turn about the normal (here by ~70°), which mixes the tilt
    # into both rows and scales it by φ/(2 sin(φ/2)) ≥ 1: the bound is conservative.
    measured = np.hypot(r[0], r[1])
    assert angle - np.radians(0.5) <= measured <= 1.15 * angle + np.radians(0.5), np.degrees(r)
    np.testing.assert_allclose(tilt.ub[:2], cfg.palm_tilt_max)
    np.testing.assert_allclose(tilt.lb[:2], -cfg.palm_tilt_max)

    ts = problem.knot_times(cfg.dt)
    xs, us = np.stack([x] * len(ts)), np.zeros((len(ts) - 1, ctx.actuation.nu))
    report = check_plan(ctx, problem, ts, xs, us, gains=cfg.contact_gains, dt=cfg.dt)
    # The deepest corner of the box's palm face (the palm frame is its centre, with the
    # box's axes) below the surface plane through the contact point.
    from cwbp_gym.robot.collision_model import _LEFT_HAND

    pdata = ctx.model.createData()
    pin.framesForwardKinematics(ctx.model, pdata, q)
    placed = pdata.oMf[ctx.model.getFrameId("left_palm")]
    hx, hy, _ = _LEFT_HAND.half
    corners = [placed.act(np.array([sx * hx, sy * hy, 0.0])) for sx in (-1, 1) for sy in (-1, 1)]
    n = palm.rotation[:, 2]  # the surface normal, out of the wall (the box lies along +z)
    expected = max(0.0, max(float((palm.position - c) @ n) for c in corners))
    assert report.hand_depth == pytest.approx(expected, abs=2e-3)
    assert (expected > 0.01) == (tilt_deg > 0)
    if expected > HAND_DEPTH_TOL:
        assert "held palm's hand" in report.reason
    else:
        assert "held palm's hand" not in report.reason
