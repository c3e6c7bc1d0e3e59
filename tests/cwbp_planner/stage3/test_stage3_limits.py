"""The joint-position limit residual: the joint rows of the full-state residual it
replaces, values and Jacobian, at random states of the G1."""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
crocoddyl = pytest.importorskip("crocoddyl")

from cwbp_planner.stage3.limit_residual import ResidualModelJointPositions  # noqa: E402


def _eval(residual, state, x):
    data = residual.createData(crocoddyl.DataCollectorMultibody(state.pinocchio.createData()))
    residual.calc(data, x)
    residual.calcDiff(data, x)
    return np.array(data.r), np.atleast_2d(np.array(data.Rx))


def test_joint_rows_equal_the_full_state_residuals_joint_rows(ctx):
    state, nu, m = ctx.state, ctx.actuation.nu, ctx.model
    full = crocoddyl.ResidualModelState(state, np.concatenate([pin.neutral(m), np.zeros(m.nv)]), nu)
    joints = ResidualModelJointPositions(state, nu)
    assert joints.nr == m.nq - 7 == 27
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = pin.randomConfiguration(m)
        q[:3] = rng.uniform(-1, 1, 3)
        x = np.concatenate([q, rng.normal(size=m.nv)])
        r_full, j_full = _eval(full, state, x)
        r, jac = _eval(joints, state, x)
        rows = slice(6, 6 + joints.nr)  # the joints' tangent rows of diff(x_neutral, x)
        np.testing.assert_allclose(r, r_full[rows], atol=1e-12)
        np.testing.assert_allclose(jac, j_full[rows], atol=1e-12)
