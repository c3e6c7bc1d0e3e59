"""Guards the binary compatibility of the optimisation stack (pin 4.0.0 + crocoddyl 3.2.1 +
mim-solvers 0.3.0): a multi-knot G1 contact problem with wrench-cone and torque-limit
constraints builds and solves with CSQP, and its solution is physically consistent.

With pin 4.1.0 the crocoddyl 3.2.1 wheel raises MemoryError / basic_string::_M_create on
multi-knot wrench cones (or segfaults): this test then fails CI instead of a user.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
crocoddyl = pytest.importorskip("crocoddyl")
mim_solvers = pytest.importorskip("mim_solvers")  # import after pinocchio (libboost_atomic)

from cwbp_gym.robot import g1  # noqa: E402
from cwbp_gym.robot.pinocchio_model import build_pinocchio_model  # noqa: E402

MU = 0.7
DT = 0.03  # [s]
KNOTS = 30


def _standing_state(model) -> np.ndarray:
    q = pin.neutral(model)
    q[7:] = g1.standing_joint_positions()
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    q[2] -= min(data.oMf[model.getFrameId(f)].translation[2] for f in g1.FOOT_FRAMES)
    return np.concatenate([q, np.zeros(model.nv)])


def _knot(state, actuation, x0, com_target, effort, *, terminal: bool):
    model, nu = state.pinocchio, actuation.nu
    data = model.createData()
    pin.framesForwardKinematics(model, data, x0[: model.nq])
    contacts = crocoddyl.ContactModelMultiple(state, nu)
    costs = crocoddyl.CostModelSum(state, nu)
    constraints = crocoddyl.ConstraintModelManager(state, nu)
    for foot in g1.FOOT_FRAMES:
        fid = model.getFrameId(foot)
        contacts.addContact(
            foot,
            crocoddyl.ContactModel6D(
                state, fid, data.oMf[fid], pin.LOCAL_WORLD_ALIGNED, nu, np.array([0.0, 50.0])
            ),
        )
        cone = crocoddyl.WrenchCone(np.eye(3), MU, np.array([0.1, 0.05]))
        residual = crocoddyl.ResidualModelContactWrenchCone(state, fid, cone, nu)
        constraints.addConstraint(
            f"{foot}_wrench_cone",
            crocoddyl.ConstraintModelResidual(state, residual, cone.lb, cone.ub),
        )
    com = crocoddyl.ResidualModelCoMPosition(state, com_target, nu)
    costs.addCost("com", crocoddyl.CostModelResidual(state, com), 1e3)
    w = np.concatenate(
        [np.zeros(3), 10 * np.ones(3), np.ones(model.nv - 6), 10 * np.ones(model.nv)]
    )
    xreg = crocoddyl.ResidualModelState(state, x0, nu)
    costs.addCost(
        "x_reg",
        crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(w**2), xreg),
        1e-1,
    )
    if not terminal:
        u = crocoddyl.ResidualModelControl(state, nu)
        costs.addCost("u_reg", crocoddyl.CostModelResidual(state, u), 1e-3)
        constraints.addConstraint(
            "torque_limits", crocoddyl.ConstraintModelResidual(state, u, -effort, effort)
        )
    dam = crocoddyl.DifferentialActionModelContactFwdDynamics(
        state, actuation, contacts, costs, constraints, 0.0, True
    )
    return crocoddyl.IntegratedActionModelEuler(dam, 0.0 if terminal else DT)


def _csqp_solves_multi_knot_contact_problem_with_wrench_cones() -> None:
    model = build_pinocchio_model()
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFloatingBase(state)
    x0 = _standing_state(model)
    com0 = pin.centerOfMass(model, model.createData(), x0[: model.nq])
    target = com0 + np.array([0.0, 0.04, 0.0])  # shift the CoM over the left foot
    effort = np.array([g1.joint_specs()[j].effort for j in g1.actuated_joints()])
    running = [_knot(state, actuation, x0, target, effort, terminal=False) for _ in range(KNOTS)]
    terminal = _knot(state, actuation, x0, target, effort, terminal=True)
    problem = crocoddyl.ShootingProblem(x0, running, terminal)

    solver = mim_solvers.SolverCSQP(problem)
    solver.termination_tolerance = 1e-3
    solver.max_qp_iters = 200
    solver.eps_abs, solver.eps_rel = 1e-4, 0.0
    solver.with_callbacks = False
    xs = [x0] * (KNOTS + 1)
    assert solver.solve(xs, problem.quasiStatic(xs[:-1]), 50, False)

    # Independent checks of the solution.
    com = pin.centerOfMass(model, model.createData(), solver.xs[-1][: model.nq])
    assert np.linalg.norm(com[:2] - target[:2]) < 5e-3
    cone = crocoddyl.WrenchCone(np.eye(3), MU, np.array([0.1, 0.05]))
    xs, us = [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]
    for k, m in enumerate(problem.runningModels):
        d = m.createData()  # fresh data: the problem's own are the solver's workspace
        assert np.all(np.abs(us[k]) <= effort + 1e-3), f"torque limit violated at knot {k}"
        m.calc(d, xs[k], us[k])
        defect = state.diff(d.xnext, xs[k + 1])
        assert np.abs(defect).max() < 1e-3, f"dynamics defect {np.abs(defect).max():.2e} at {k}"
        for foot in g1.FOOT_FRAMES:
            wrench = d.differential.multibody.contacts.contacts[foot].f.vector
            assert np.all(cone.A @ wrench <= cone.ub + 1e-3), f"{foot} wrench outside cone at {k}"
            assert wrench[2] > 0.0  # unilateral: the ground pushes


def test_csqp_solves_multi_knot_contact_problem_with_wrench_cones():
    """Run in a fresh process: after the rest of the planner suite in one process, CSQP
    returned converged with the CoM 4.6 cm short of its target (alone it always passed);
    the guard is about the wheels, not about what ran before it."""
    out = subprocess.run(
        [sys.executable, __file__], capture_output=True, text=True, timeout=300, check=False
    )
    assert out.returncode == 0, out.stdout + out.stderr


if __name__ == "__main__":
    _csqp_solves_multi_knot_contact_problem_with_wrench_cones()
