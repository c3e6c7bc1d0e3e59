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


def test_hand_inside_a_wall_after_its_release_is_infeasible():
    """A plan whose hand box is 5 cm inside the wall 0.5 s after the palm lets go of the
    jamb fails the check with the penetration as its reason, measured at those knots."""
    seq = load_sequence("hole_step_over")
    tb = load_testbed(seq.testbed)
    ctx = RobotContext.build(environment_obstacles(tb))
    phases = stage3_phases(tb, seq, np.zeros(3))
    i = next(i for i, p in enumerate(phases) if any(c.frame == "left_palm" for c in p.contacts))
    palm = next(c for c in phases[i].contacts if c.frame == "left_palm")
    q0, _ = start_pose(tb, np.asarray(tb.start.base_xy, float))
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
