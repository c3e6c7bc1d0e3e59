"""The Stage-3 seed: balanced contact forces inside their cones and within the torque
limits (against crocoddyl's quasi-static torques), and the C¹ IK reference."""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
crocoddyl = pytest.importorskip("crocoddyl")
pytest.importorskip("proxsuite")

from cwbp_gym.robot import g1  # noqa: E402
from cwbp_planner.stage3 import (  # noqa: E402
    RobotContext,
    Stage3Config,
    Stage3Phase,
    Stage3Problem,
    SurfaceContact,
)
from cwbp_planner.stage3.csqp import build_shooting_problem  # noqa: E402
from cwbp_planner.stage3.reference import interpolated_reference  # noqa: E402
from cwbp_planner.stage3.seed import _cone, balanced_controls  # noqa: E402


@pytest.fixture(scope="module")
def ctx():
    return RobotContext.build()


def _standing(model) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    data = model.createData()
    q = pin.neutral(model)
    q[7:] = g1.standing_joint_positions()
    pin.framesForwardKinematics(model, data, q)
    q[2] -= min(data.oMf[model.getFrameId(f)].translation[2] for f in g1.FOOT_FRAMES)
    pin.framesForwardKinematics(model, data, q)
    return q, {f: data.oMf[model.getFrameId(f)].translation.copy() for f in g1.PLANNING_FRAMES}


def _feet_and_palm_on_a_wall(ctx) -> tuple[Stage3Problem, np.ndarray]:
    """Standing, both feet on the floor and the right palm on a wall (normal +y) where it
    hangs: the feet can hold everything, the wall's cone (μ 0.5) little of the weight."""
    q, p = _standing(ctx.model)
    wall = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # columns: x, tangent z, normal +y
    feet = [
        SurfaceContact(frame=f, position=p[f], rotation=np.eye(3), mu=0.7) for f in g1.FOOT_FRAMES
    ]
    palm = SurfaceContact(frame="right_palm", position=p["right_palm"], rotation=wall, mu=0.5)
    contacts = (*feet, palm)
    x = np.concatenate([q, np.zeros(ctx.model.nv)])
    problem = Stage3Problem(
        phases=(Stage3Phase(duration=0.2, contacts=contacts),),
        x0=x,
        frame_reference=lambda t: p,
        state_reference=lambda t: x,
        tracked_frames=("torso",),
    )
    return problem, x


def _inside(contact, f: np.ndarray, tol: float = 1e-6) -> bool:
    amat, lb, ub = _cone(contact, 4)
    r = amat @ f
    return bool(np.all(r <= ub + tol) and np.all(r >= lb - tol))


def test_balanced_seed_keeps_forces_in_cones_and_torques_in_limits(ctx) -> None:
    problem, x = _feet_and_palm_on_a_wall(ctx)
    cfg = Stage3Config(self_collision=False, environment_collision=False)
    ts = problem.knot_times(cfg.dt)
    xs = [x.copy() for _ in ts]
    us, forces = balanced_controls(ctx, problem, ts, xs, cfg.dt)
    palm = problem.phases[0].contacts[-1]
    for u, f in zip(us, forces, strict=True):
        assert np.all(np.abs(u) <= ctx.effort + 1e-6)
        for c in problem.phases[0].contacts:
            assert _inside(c, f[c.frame]), c.frame
        # Statics: the contact forces carry the weight (m g = 35 kg x 9.81).
        total = sum(f[c.frame][:3] for c in problem.phases[0].contacts)
        mass = pin.computeTotalMass(ctx.model)
        assert total == pytest.approx([0.0, 0.0, mass * 9.81], abs=0.5)
    # The forward contact dynamics under the seed torques stay at rest: no gaps.
    shooting = build_shooting_problem(ctx, cfg, problem, ts)
    for k, model in enumerate(shooting.runningModels):
        data = model.createData()
        model.calc(data, xs[k], us[k])
        assert np.abs(ctx.state.diff(xs[k + 1], data.xnext)).max() < 1e-4
    # crocoddyl's minimum-norm quasi-static torques hang weight on the wall, outside its
    # cone (what the balanced seed replaces).
    qs = shooting.quasiStatic(xs[:-1])
    data = shooting.runningModels[0].createData()
    shooting.runningModels[0].calc(data, xs[0], qs[0])
    f_palm = data.differential.multibody.contacts.contacts.todict()["right_palm"].f.vector[:3]
    assert not _inside(palm, f_palm, tol=1e-3)


def test_smooth_reference_is_c1_and_rests_at_flagged_keys(ctx) -> None:
    model = ctx.model
    q0, _ = _standing(model)
    keys = [q0.copy() for _ in range(4)]
    rng = np.random.default_rng(3)
    for q in keys[1:]:
        q[:3] += rng.uniform(-0.05, 0.05, 3)
        q[7:] += rng.uniform(-0.3, 0.3, model.nq - 7)
    keys[2][3:7] = pin.Quaternion(pin.exp3(np.array([0.1, -0.2, 0.3]))).coeffs()
    times = np.array([0.0, 0.5, 1.0, 1.7])
    ref = interpolated_reference(model, times, keys, rest=[True, False, True, True])
    nq = model.nq
    for t, q in zip(times, keys, strict=True):  # passes through the keys
        assert np.abs(pin.difference(model, ref(t)[:nq], q)).max() < 1e-9
    assert np.abs(ref(1.0)[nq:]).max() < 1e-9  # rests where flagged ...
    assert np.abs(ref(0.5)[nq:]).max() > 0.1  # ... and moves through the others
    h = 1e-6
    for t in (0.2, 0.5 - 1e-3, 0.5 + 1e-3, 1.3):  # v is dq/dt
        fd = pin.difference(model, ref(t - h)[:nq], ref(t + h)[:nq]) / (2 * h)
        assert fd == pytest.approx(ref(t)[nq:], abs=1e-4)
    # Continuous at an interior key: exactly for the joints; the base's key velocity
    # lives in the tangent space of a different key on each side (a few % apart).
    after, before = ref(0.5 + 1e-7)[nq:], ref(0.5 - 1e-7)[nq:]
    assert np.abs(after[6:] - before[6:]).max() < 1e-5
    assert np.abs(after[:6] - before[:6]).max() < 0.05 * np.abs(before[:6]).max()
