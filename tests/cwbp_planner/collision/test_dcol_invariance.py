"""Invariances, degenerate poses, agreement between solver paths, and input validation."""

from __future__ import annotations

import numpy as np
import pytest

from cwbp_planner.collision import (
    Box,
    Capsule,
    CollisionError,
    Ellipsoid,
    PairSet,
    Polytope,
    Pose,
    Sphere,
    capsule_proximity,
    proximity,
    proximity_and_gradient,
    proximity_batch,
)
from cwbp_planner.collision.coal_bridge import coal_distance
from cwbp_planner.collision.conic import socp_proximity
from cwbp_planner.collision.rotations import random_rotations

NAMES = ("sphere", "capsule", "ellipsoid", "box", "polytope")
PAIRS = [(a, b) for i, a in enumerate(NAMES) for b in NAMES[i:]]


@pytest.mark.parametrize(("name_a", "name_b"), PAIRS)
def test_rigid_transform_and_pair_order(name_a, name_b, shapes, poses) -> None:
    """α* is unchanged by a common rigid motion and by swapping the pair; gradients follow."""
    shape_a, shape_b = shapes[name_a], shapes[name_b]
    rng = np.random.default_rng(400 + PAIRS.index((name_a, name_b)))
    pa, ra, pb, rb = poses(rng, 300, shape_a.size + shape_b.size)
    res = proximity_batch(shape_a, shape_b, pa, ra, pb, rb)

    q = random_rotations(rng, 1)[0]
    t = rng.normal(size=3)
    moved = proximity_batch(shape_a, shape_b, pa @ q.T + t, q @ ra, pb @ q.T + t, q @ rb)
    np.testing.assert_allclose(moved.alpha, res.alpha, rtol=1e-9)
    np.testing.assert_allclose(moved.grad_pos_b, res.grad_pos_b @ q.T, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(moved.grad_rot_a, res.grad_rot_a @ q.T, rtol=1e-6, atol=1e-8)

    swapped = proximity_batch(shape_b, shape_a, pb, rb, pa, ra)
    np.testing.assert_allclose(swapped.alpha, res.alpha, rtol=1e-9)
    np.testing.assert_allclose(swapped.gradient, res.swapped().gradient, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize(("name_a", "name_b"), PAIRS)
def test_coincident_origins_and_homogeneity(name_a, name_b, shapes, poses) -> None:
    """α* = 0 with a zero gradient at coincident origins; α*(t d) = t α*(d) down to 1e-12 m."""
    shape_a, shape_b = shapes[name_a], shapes[name_b]
    pa, ra, pb, rb = poses(np.random.default_rng(9), 20, shape_a.size + shape_b.size)
    res = proximity_batch(shape_a, shape_b, pa, ra, pa, rb)
    assert np.all(res.alpha == 0.0)
    assert np.all(res.gradient == 0.0)
    d = pb - pa
    origin = np.zeros_like(pa)  # so that the tiny offsets are represented exactly
    base = proximity_batch(shape_a, shape_b, origin, ra, d, rb)
    for scale in (1e-3, 1e-8, 1e-11 / np.linalg.norm(d, axis=1).max()):
        tiny = proximity_batch(shape_a, shape_b, origin, ra, scale * d, rb)
        np.testing.assert_allclose(tiny.alpha, scale * base.alpha, rtol=1e-8)
        np.testing.assert_allclose(tiny.grad_pos_b, base.grad_pos_b, rtol=1e-6, atol=1e-8)


def test_closed_form_equals_socp(shapes, poses) -> None:
    """The sphere/capsule closed form and the SOCP agree to ~1e-12."""
    rng = np.random.default_rng(12)
    for a, b in [("sphere", "sphere"), ("sphere", "capsule"), ("capsule", "capsule")]:
        sa, sb = shapes[a], shapes[b]
        pa, ra, pb, rb = poses(rng, 2000, sa.size + sb.size)
        closed = proximity_batch(sa, sb, pa, ra, pb, rb)
        conic = socp_proximity(sa, sb, pa, ra, pb, rb)
        np.testing.assert_allclose(conic.alpha, closed.alpha, rtol=1e-10)
        np.testing.assert_allclose(conic.gradient, closed.gradient, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(conic.point, closed.point, atol=1e-10)


def test_equivalent_shapes_agree(poses) -> None:
    """A capsule of length 0, a round ellipsoid and a sphere; a Box and its Polytope."""
    rng = np.random.default_rng(13)
    pa, ra, pb, rb = poses(rng, 500, 0.4)
    cap = Capsule(0.1, 0.3)
    ref = proximity_batch(Sphere(0.08), cap, pa, ra, pb, rb).alpha
    for twin in (Capsule(0.08, 0.0), Ellipsoid(np.eye(3) / 0.08)):
        np.testing.assert_allclose(proximity_batch(twin, cap, pa, ra, pb, rb).alpha, ref, rtol=1e-9)
    box = Box([0.05, 0.1, 0.15])
    poly = Polytope(*box.halfspaces())
    ell = Ellipsoid.from_semi_axes([0.05, 0.1, 0.2])
    np.testing.assert_allclose(
        proximity_batch(poly, ell, pa, ra, pb, rb).alpha,
        proximity_batch(box, ell, pa, ra, pb, rb).alpha,
        rtol=1e-9,
    )


def test_closed_form_parallel_and_axis_aligned_capsules() -> None:
    """Hand-checked cases, including exactly parallel axes (the slab piece is skipped)."""
    z, x = np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]])
    origin = np.zeros((1, 3))
    # Side by side, parallel: gap 0.5 between axes, radii 0.1 + 0.15.
    res = capsule_proximity(origin, z, 0.1, 0.4, [[0.5, 0.0, 0.1]], z, 0.15, 0.2)
    assert res.alpha[0] == pytest.approx(2.0)
    np.testing.assert_allclose(res.grad_pos_b[0], [1 / 0.25, 0.0, 0.0], atol=1e-12)
    # End to end along the common axis: α (h_a + h_b + ρ) = 1.
    res = capsule_proximity(origin, z, 0.1, 0.4, [[0.0, 0.0, 1.0]], z, 0.1, 0.2)
    assert res.alpha[0] == pytest.approx(1.0 / (0.2 + 0.1 + 0.2))
    # Crossed axes at distance 0.6 along y: the slab, α = 0.6 / ρ.
    res = capsule_proximity(origin, z, 0.1, 0.4, [[0.0, 0.6, 0.0]], x, 0.2, 1.0)
    assert res.alpha[0] == pytest.approx(2.0)
    np.testing.assert_allclose(res.point[0], [0.0, 0.2, 0.0], atol=1e-12)


def test_single_pair_api_and_coal_bridge() -> None:
    sphere, box = Sphere(0.1), Box([0.1, 0.2, 0.3])
    pose_a = Pose(np.zeros(3))
    pose_b = Pose(np.array([0.5, 0.0, 0.0]))
    alpha = proximity(sphere, pose_a, box, pose_b)
    assert alpha == pytest.approx(0.5 / 0.2)
    res = proximity_and_gradient(sphere, pose_a, box, pose_b)
    assert res.alpha.shape == () and res.grad_pos_b.shape == (3,)
    np.testing.assert_allclose(res.grad_pos_b, [1 / 0.2, 0.0, 0.0], atol=1e-9)
    assert coal_distance(sphere, pose_a, box, pose_b) == pytest.approx(0.3)
    assert coal_distance(sphere, pose_a, box, pose_b, scale=alpha) == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(CollisionError, match="gradient=False"):
        _ = proximity_batch(sphere, Sphere(0.1), [[0, 0, 0]], [np.eye(3)], [[1, 0, 0]],
                            [np.eye(3)], gradient=False).grad_pos_a  # fmt: skip


@pytest.mark.parametrize(
    "make",
    [
        lambda: Sphere(-1.0),
        lambda: Sphere(float("nan")),
        lambda: Capsule(0.1, -0.2),
        lambda: Ellipsoid(np.diag([1.0, 1.0, 0.0])),
        lambda: Box([0.1, 0.0, 0.1]),
        lambda: Polytope(np.eye(3), np.ones(3)),  # fewer than 4 faces
        lambda: Polytope(np.vstack([np.eye(3), -np.eye(3)]), -np.ones(6)),  # origin outside
        lambda: Polytope(np.vstack([np.eye(3), [[-1.0, -1.0, 0.0]]]), np.ones(4)),  # unbounded
        lambda: Pose(np.zeros(3), 2.0 * np.eye(3)),
        lambda: Pose(np.zeros(3), -np.eye(3)),
        lambda: Pose(np.zeros(2)),
    ],
)
def test_invalid_inputs_raise(make) -> None:
    with pytest.raises(CollisionError):
        make()


def test_pair_set_equals_direct_calls() -> None:
    """Pairs in either order, capsule-capsule, sphere-sphere and SOCP pairs in one set."""
    shapes = [Capsule(0.12, 0.5), Sphere(0.05), Capsule(0.04, 0.3), Sphere(0.07), Box([0.1] * 3)]
    pairs = [(0, 1), (1, 0), (3, 2), (0, 2), (1, 3), (4, 0), (1, 4), (2, 4)]
    rng = np.random.default_rng(14)
    pos, rot = rng.normal(scale=0.2, size=(5, 3)), random_rotations(rng, 5)
    res = PairSet(shapes, pairs).evaluate(pos, rot)
    for k, (i, j) in enumerate(pairs):
        ref = proximity_batch(shapes[i], shapes[j], pos[[i]], rot[[i]], pos[[j]], rot[[j]])
        assert res.alpha[k] == pytest.approx(ref.alpha[0], rel=1e-12)
        np.testing.assert_allclose(res.gradient[k], ref.gradient[0], rtol=1e-9, atol=1e-12)


def test_invalid_batches_and_pair_sets_raise() -> None:
    s, eye = Sphere(0.1), np.eye(3)[None]
    cap = Capsule(0.1, 0.2)
    with pytest.raises(CollisionError, match="unit"):
        proximity_batch(cap, s, np.zeros((1, 3)), 2 * eye, np.ones((1, 3)), eye)
    with pytest.raises(CollisionError, match="proper"):
        proximity_batch(s, Box([0.1] * 3), np.zeros((1, 3)), -eye, np.ones((1, 3)), eye)
    with pytest.raises(CollisionError, match="batch sizes"):
        proximity_batch(s, s, np.zeros((1, 3)), eye, np.ones((2, 3)), np.repeat(eye, 2, 0))
    with pytest.raises(CollisionError, match="finite"):
        proximity_batch(s, s, np.full((1, 3), np.nan), eye, np.ones((1, 3)), eye)
    with pytest.raises(CollisionError, match="one of"):
        proximity_batch(s, "box", np.zeros((1, 3)), eye, np.ones((1, 3)), eye)
    with pytest.raises(CollisionError, match="pairs"):
        PairSet([s, s], [(0, 0)])
    with pytest.raises(CollisionError, match="pairs"):
        PairSet([s, s], [(0, 2)])
