"""The independent check's contact dynamics against crocoddyl's (the two engines of a
plan's dynamics must agree), with Baumgarte position and velocity gains, at states whose
contacts are off their targets and moving."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from cwbp_gym.robot import g1
from cwbp_planner.stage3 import Stage3Config, Stage3Phase, SurfaceContact
from cwbp_planner.stage3.feasibility import check_plan, contact_dynamics
from cwbp_planner.stage3.problem import knot_model


def _contacts(ctx, q) -> tuple[SurfaceContact, ...]:
    """Both feet and the left palm held at targets 1-3 cm and a few degrees off where
    they are at ``q`` (so the position gain acts)."""
    m = ctx.model
    data = m.createData()
    pin.framesForwardKinematics(m, data, q)
    out = []
    for i, frame in enumerate(("left_foot", "right_foot", "left_palm")):
        oMf = data.oMf[m.getFrameId(frame)]
        tilt = pin.exp3(np.array([0.03, -0.02, 0.05]) * (i + 1))
        out.append(
            SurfaceContact(
                frame=frame,
                position=oMf.translation + np.array([0.01, -0.02, 0.03]) * (i + 1) / 3,
                rotation=oMf.rotation @ tilt,
                mu=0.7,
            )
        )
    return tuple(out)


@pytest.mark.parametrize("gains", [(0.0, 25.0), (150.0, 25.0)])
def test_check_dynamics_agree_with_crocoddyl(ctx, flat, gains):
    """Joint accelerations of the check's KKT solve equal crocoddyl's contact forward
    dynamics (``xout``) to 1e-8 relative, with and without a position gain."""
    rng = np.random.default_rng(3)
    m = ctx.model
    q = pin.neutral(m)
    q[7:] = g1.standing_joint_positions() + 0.05 * rng.standard_normal(m.nq - 7)
    v = 0.3 * rng.standard_normal(m.nv)
    tau = 5.0 * rng.standard_normal(ctx.actuation.nu)
    contacts = _contacts(ctx, q)
    cfg = dataclasses.replace(Stage3Config(), contact_gains=gains)
    problem = dataclasses.replace(
        flat.problem(ctx), phases=(Stage3Phase(duration=1.0, contacts=contacts),)
    )
    model = knot_model(ctx, cfg, problem, 0.0)
    data = model.createData()
    model.differential.calc(data.differential, np.concatenate([q, v]), tau)
    expected = np.array(data.differential.xout)
    a, _ = contact_dynamics(m, m.createData(), q, v, tau, contacts, gains)
    assert np.allclose(a, expected, rtol=1e-8, atol=1e-8 * np.abs(expected).max())
    if gains[0]:  # the gain changes the answer: the test sees it
        a0, _ = contact_dynamics(m, m.createData(), q, v, tau, contacts, (0.0, gains[1]))
        assert np.abs(a0 - expected).max() > 1e-3 * np.abs(expected).max()


@pytest.mark.parametrize(
    ("shift", "offset", "slip", "reason"),
    [
        ((0.0, 0.0, 0.02), 0.02, 0.0, "off its surface"),  # 2 cm above its target
        ((0.03, 0.0, 0.0), 0.0, 0.03, "along its surface"),  # 3 cm beside it
        ((0.015, 0.0, 0.005), 0.005, 0.015, None),  # within both tolerances
    ],
)
def test_check_measures_a_held_contact_against_its_target(ctx, flat, shift, offset, slip, reason):
    """A plan whose held foot stands away from its target is measured off the surface's
    plane and along it, and rejected with that reason beyond the tolerances."""
    problem = flat.problem(ctx)
    cfg = Stage3Config()
    ts = problem.knot_times(cfg.dt)[:3]
    x0 = np.asarray(problem.x0)
    first = problem.phases[0].contacts[0]
    moved = dataclasses.replace(first, position=first.position - np.asarray(shift))
    off = dataclasses.replace(
        problem,
        phases=(
            dataclasses.replace(
                problem.phases[0], contacts=(moved, *problem.phases[0].contacts[1:])
            ),
            *problem.phases[1:],
        ),
    )
    xs, us = np.stack([x0] * len(ts)), np.zeros((len(ts) - 1, ctx.actuation.nu))
    report = check_plan(ctx, off, ts, xs, us, gains=cfg.contact_gains, dt=cfg.dt)
    assert report.contact_offset == pytest.approx(offset, abs=1e-9)
    assert report.contact_slip == pytest.approx(slip, abs=1e-9)
    if reason:
        assert reason in report.reason
    else:
        assert "held contact" not in report.reason
