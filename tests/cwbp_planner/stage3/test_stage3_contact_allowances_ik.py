"""Collision exemptions of contacts, distance Jacobians and the collision-aware IK of the
Stage-3 reference."""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
pytest.importorskip("crocoddyl")

from cwbp_gym.registry import load_testbed  # noqa: E402
from cwbp_gym.robot import g1  # noqa: E402
from cwbp_planner.stage3 import RobotContext, Stage3Phase, SurfaceContact  # noqa: E402
from cwbp_planner.stage3.collision_residual import distances_and_jacobians  # noqa: E402
from cwbp_planner.stage3.problem import exempt_pairs  # noqa: E402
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


def test_contacts_are_exempt_against_their_obstacle_only_while_held(hole_ctx) -> None:
    """The hand box is exempt against the wall carrying its jamb at the knots of the
    palm's contact phase and, with ``release_dt``, at the knot that releases it (the
    Euler step leaves the palm on the wall for that knot): a knot before or after that, it
    is constrained like every pair; the forearm and the other wall never are exempt."""
    floor = SurfaceContact(frame="left_foot", position=np.zeros(3), rotation=np.eye(3), mu=0.8)
    palm = _palm_on_left_jamb()
    phases = (
        Stage3Phase(duration=3.0, contacts=(floor,)),
        Stage3Phase(duration=3.0, contacts=(floor, palm)),
        Stage3Phase(duration=3.0, contacts=(floor,)),
    )
    names = {pid: (prim, obs) for pid, prim, obs in hole_ctx.env_pairs}
    hand = next(p for p, k in names.items() if k == ("left_hand", "wall_left"))

    dt = 0.04
    for t in (1.0, 2.96, 6.04, 8.0):
        assert exempt_pairs(hole_ctx, phases, t, release_dt=dt) == set(), t
    for t in (3.0, 4.5, 5.96, 6.0):
        assert exempt_pairs(hole_ctx, phases, t, release_dt=dt) == {hand}, t
    # Without the release exemption the knot that lets go is constrained.
    assert exempt_pairs(hole_ctx, phases, 6.0) == set()
    assert exempt_pairs(hole_ctx, phases, 5.96) == {hand}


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
    # Within 2 cm of the 5 mm bound (a penalty, not hard: the palm pulled 2 cm past the
    # hand box face into the chest pushes the box ~1.2 cm in).
    assert worst(q_safe) > -0.015
    pin.framesForwardKinematics(m, data, q_safe)
    for f, p in feet.items():
        assert np.linalg.norm(data.oMf[m.getFrameId(f)].translation - p) < 2e-3


def test_collision_bounds_are_the_margin_unless_overridden(hole_ctx) -> None:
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

    # 0.2 s before the palm touches: the hand box is bound like the forearm.
    margin = cfg.collision_margin
    np.testing.assert_allclose(bounds(), [margin, margin])
    np.testing.assert_allclose(bounds(collision_lower={pairs[1]: -0.04}), [margin, -0.04])
