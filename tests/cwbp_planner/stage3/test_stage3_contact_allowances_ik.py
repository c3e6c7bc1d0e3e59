"""Contact allowances of collision pairs near contacts, distance Jacobians and the
collision-aware IK of the Stage-3 reference."""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
pytest.importorskip("crocoddyl")

from cwbp_gym.registry import load_testbed  # noqa: E402
from cwbp_gym.robot import g1  # noqa: E402
from cwbp_planner.stage3 import RobotContext, Stage3Phase, SurfaceContact  # noqa: E402
from cwbp_planner.stage3.collision_residual import distances_and_jacobians  # noqa: E402
from cwbp_planner.stage3.problem import (  # noqa: E402
    CONTACT_TRANSITION,
    contact_depth,
    pair_allowances,
)
from cwbp_planner.stage3.reference import IKCollisions, IKTask, solve_ik  # noqa: E402
from cwbp_planner.stage3.testbed import environment_obstacles  # noqa: E402


@pytest.fixture(scope="module")
def hole_ctx():
    return RobotContext.build(environment_obstacles(load_testbed("Hole")))


def _standing(model) -> np.ndarray:
    data = model.createData()
    q = pin.neutral(model)
    q[7:] = g1.standing_joint_positions()
    pin.framesForwardKinematics(model, data, q)
    q[2] -= min(data.oMf[model.getFrameId(f)].translation[2] for f in g1.FOOT_FRAMES)
    return q


def _palm_on_left_jamb() -> SurfaceContact:
    return SurfaceContact(
        frame="left_palm",
        position=np.array([0.35, 0.3825, 0.95]),
        rotation=np.eye(3),
        mu=0.8,
        surface="jamb_left",
        obstacle="wall_left",
    )


def test_contact_depth_is_how_far_the_primitive_reaches_past_its_frame() -> None:
    # Palm sphere (r 0.078) centred 2 mm from the palm frame; sole frame on the foot box.
    assert contact_depth("left_palm", "left_hand") == pytest.approx(0.078 - 0.002, abs=1e-9)
    assert contact_depth("right_foot", "right_foot") == pytest.approx(0.0, abs=1e-9)
    # Knee frame 3 cm above the shin capsule's core (r 0.074).
    assert contact_depth("left_knee", "left_shin") == pytest.approx(0.074 - 0.03, abs=1e-9)
    assert contact_depth("left_palm", "left_forearm") == 0.0  # not on the palm's link


def test_allowances_exempt_contacts_and_bound_transitions(hole_ctx) -> None:
    floor = SurfaceContact(frame="left_foot", position=np.zeros(3), rotation=np.eye(3), mu=0.8)
    palm = _palm_on_left_jamb()
    phases = (
        Stage3Phase(duration=3.0, contacts=(floor,)),
        Stage3Phase(duration=3.0, contacts=(floor, palm)),
        Stage3Phase(duration=3.0, contacts=(floor,)),
    )
    names = {pid: (prim, obs) for pid, prim, obs in hole_ctx.env_pairs}
    hand = next(p for p, k in names.items() if k == ("left_hand", "wall_left"))
    forearm = next(p for p, k in names.items() if k == ("left_forearm", "wall_left"))
    other = next(p for p, k in names.items() if k == ("left_hand", "wall_right"))

    assert pair_allowances(hole_ctx, phases, 1.0) == {}  # far from the contact
    before = pair_allowances(hole_ctx, phases, 3.0 - 0.5 * CONTACT_TRANSITION)
    assert before == {hand: pytest.approx(contact_depth("left_palm", "left_hand"))}
    during = pair_allowances(hole_ctx, phases, 4.5)
    assert during[hand] == np.inf and forearm not in during and other not in during
    after = pair_allowances(hole_ctx, phases, 6.0 + 0.5 * CONTACT_TRANSITION)
    assert set(after) == {hand}
    assert pair_allowances(hole_ctx, phases, 6.0 + 1.5 * CONTACT_TRANSITION) == {}


def test_distance_jacobians_match_finite_differences(hole_ctx) -> None:
    m, g = hole_ctx.model, hole_ctx.geometry
    objects = [(g.geometryObjects[p.first], g.geometryObjects[p.second]) for p in g.collisionPairs]
    data = m.createData()

    def evaluate(q):
        pin.framesForwardKinematics(m, data, q)
        pin.computeJointJacobians(m, data, q)
        return distances_and_jacobians(m, data, objects)

    rng = np.random.default_rng(0)
    q = pin.integrate(m, _standing(m), rng.normal(size=m.nv) * 0.3)
    _, jac = evaluate(q)
    eps, fd = 1e-6, np.zeros_like(jac)
    for i in range(m.nv):
        dq = np.zeros(m.nv)
        dq[i] = eps
        fd[:, i] = (
            evaluate(pin.integrate(m, q, dq))[0] - evaluate(pin.integrate(m, q, -dq))[0]
        ) / (2 * eps)
    np.testing.assert_allclose(jac, fd, atol=1e-5)


def test_collision_aware_ik_keeps_the_arm_out_of_the_torso() -> None:
    ctx = RobotContext.build()
    m = ctx.model
    q0 = _standing(m)
    data = m.createData()
    pin.framesForwardKinematics(m, data, q0)
    feet = {f: data.oMf[m.getFrameId(f)].translation.copy() for f in g1.FOOT_FRAMES}
    torso = data.oMf[m.getFrameId("torso")]
    held = {**feet, "torso": torso.translation.copy()}
    # The right palm pulled into the chest: reached only through the torso capsule.
    target = torso.translation + torso.rotation @ np.array([0.03, 0.0, 0.14])
    task = IKTask(
        positions={**held, "right_palm": target},
        position_weights={**{f: 100.0 for f in held}, "right_palm": 1.0},
        rotations={**{f: np.eye(3) for f in feet}, "torso": torso.rotation.copy()},
    )
    ids = tuple(ctx.self_pairs)
    col = IKCollisions(geometry=ctx.geometry, pair_ids=ids, lower=np.full(len(ids), 0.005))
    objects = col.objects(range(len(ids)))

    def worst(q):
        pin.framesForwardKinematics(m, data, q)
        pin.computeJointJacobians(m, data, q)
        return distances_and_jacobians(m, data, objects)[0].min()

    q_free, _ = solve_ik(m, q0, task)
    q_safe, _ = solve_ik(m, q0, task, collisions=col)
    assert worst(q_free) < -0.03  # the case collides
    assert worst(q_safe) > -0.005  # within 1 cm of the 5 mm bound (a penalty, not hard)
    pin.framesForwardKinematics(m, data, q_safe)
    for f, p in feet.items():
        assert np.linalg.norm(data.oMf[m.getFrameId(f)].translation - p) < 2e-3


def test_collision_bounds_follow_allowances_and_continuation_overrides(hole_ctx) -> None:
    from cwbp_planner.stage3 import Stage3Config, Stage3Problem
    from cwbp_planner.stage3.problem import knot_model

    m = hole_ctx.model
    x0 = np.concatenate([_standing(m), np.zeros(m.nv)])
    feet = tuple(
        SurfaceContact(frame=f, position=np.zeros(3), rotation=np.eye(3), mu=0.8)
        for f in g1.FOOT_FRAMES
    )
    palm = _palm_on_left_jamb()
    problem = Stage3Problem(
        phases=(
            Stage3Phase(duration=1.0, contacts=feet),
            Stage3Phase(duration=1.0, contacts=(*feet, palm)),
        ),
        x0=x0,
        frame_reference=lambda t: {},
        state_reference=lambda t: x0,
        tracked_frames=(),
    )
    names = {(prim, obs): pid for pid, prim, obs in hole_ctx.env_pairs}
    pairs = [names[("left_hand", "wall_left")], names[("left_forearm", "wall_left")]]
    cfg = Stage3Config()

    def bounds(**kw) -> np.ndarray:
        model = knot_model(hole_ctx, cfg, problem, 0.8, collision_pairs=pairs, **kw)
        item = model.differential.constraints.constraints.todict()["collisions"]
        return np.asarray(item.constraint.lb)

    depth = contact_depth("left_palm", "left_hand")  # 0.2 s before the palm touches
    np.testing.assert_allclose(bounds(), [cfg.collision_margin - depth, cfg.collision_margin])
    np.testing.assert_allclose(
        bounds(collision_lower={pairs[1]: -0.04}), [cfg.collision_margin - depth, -0.04]
    )
