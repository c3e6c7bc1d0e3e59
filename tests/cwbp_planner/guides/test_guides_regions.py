"""Region padding, projection and the region-chain search; reachable sets."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cwbp_gym.registry import load_testbed
from cwbp_gym.registry.types import FreeRegion
from cwbp_gym.robot import g1
from cwbp_planner.guides.grid import _stance_regions, region_path
from cwbp_planner.guides.reachability import REACH_FRAMES, reachable_sets
from cwbp_planner.guides.regions import (
    Polytope,
    blocked_faces,
    frame_polytopes,
    pad_region,
    project,
)
from cwbp_planner.guides.schedule import start_pose


def _box(lo, hi, name="r") -> FreeRegion:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    A = np.vstack([np.eye(3), -np.eye(3)])
    return FreeRegion(
        name=name, A=A, b=np.concatenate([hi, -lo]), groups=("torso",), vertices=corners
    )


def test_only_blocked_faces_are_padded() -> None:
    region = _box([0, 0, 0], [1, 1, 1])
    wall = (np.array([[-1.0, 0, 0]]), np.array([-1.05]), None)  # x >= 1.05: 5 cm past x = 1
    blocked = blocked_faces(region, 0.1, [wall])
    assert blocked.tolist() == [True, False, False, False, False, False]
    p = pad_region(region, 0.1, [], blocked)
    assert np.allclose(p.b, [0.9, 1, 1, 0, 0, 0])
    assert not blocked_faces(region, 0.04, [wall]).any()  # the ball does not reach the wall
    # A contact face stays put even when blocked.
    p = pad_region(region, 0.1, [(np.array([1.0, 0, 0]), 1.0)], blocked)
    assert np.isclose(p.b[0], 1.0)


def test_testbed_padding_keeps_contact_faces() -> None:
    tb = load_testbed("Hole")
    foot = {p.name: p for p in frame_polytopes(tb, "left_foot", ["floor_before"])}
    bare = {p.name: p for p in frame_polytopes(tb, "left_foot", [])}
    floor = np.array([0.0, 0.0, 0.0])
    assert foot["before"].contains(floor) and not bare["before"].contains(floor)


def test_region_path_through_an_overlap_and_projection() -> None:
    a = Polytope("a", np.vstack([np.eye(3), -np.eye(3)]), np.array([1.0, 1, 1, 0, 0, 0]))
    b = Polytope("b", a.A, np.array([2.0, 1, 1, -0.8, 0, 0]))
    chain, lengths, pts = region_path([a, b], np.array([0.1, 0.5, 0.5]), np.array([1.9, 0.5, 0.5]))
    assert chain == [0, 1] and len(pts) == 3
    assert a.contains(pts[1]) and b.contains(pts[1])
    assert np.isclose(sum(lengths), 1.8, atol=1e-3)
    x = project([a], np.array([3.0, 0.5, 0.5]), margin=0.01)
    assert np.allclose(x, [0.99, 0.5, 0.5], atol=1e-6)


def _box_poly(name, lo, hi) -> Polytope:
    return Polytope(name, np.vstack([np.eye(3), -np.eye(3)]), np.concatenate([hi, -np.asarray(lo)]))


def test_region_path_finds_the_shortest_chain_through_long_thin_overlaps() -> None:
    # ObstructedHole's door-side regions span the whole domain in x, so the Chebyshev
    # centres of their overlaps with `before` and `after` sit anywhere along x. From the
    # left foot's start to its landing, the chain through the door's left side is the
    # shortest (1.18 m against 1.20 m through its right side, 1.53 m over the middle).
    tb = load_testbed("ObstructedHole")
    polys = frame_polytopes(tb, "left_foot", ["floor_before", "floor_after"])
    names = [p.name for p in polys]
    start, end = np.array([0.039, 0.119, 0.0]), np.array([0.55, 0.119, 0.0])
    chain, lengths, _ = region_path(polys, start, end)
    assert [names[i] for i in chain] == ["before", "door_left", "after"]
    assert np.isclose(sum(lengths), 1.18, atol=5e-3)


def test_a_moving_leg_does_not_cross_over_the_other_foot() -> None:
    # obstructed_right_step, phase 3: the right foot stands on the sill right of the low
    # obstruction; the left foot and knee go from the floor before the door to the floor
    # after it, through the door's left side (not its right side, over the right foot).
    tb = load_testbed("ObstructedHole")
    stance = {"right_foot": np.array([0.35, -0.08, 0.40])}
    ends = {
        "left_foot": ([0.039, 0.119, 0.0], [0.55, 0.119, 0.0]),
        "left_knee": ([0.10, 0.12, 0.35], [0.58, 0.12, 0.35]),
    }
    for frame, (start, end) in ends.items():
        floors = ["floor_before", "floor_after"] if "foot" in frame else []
        polys = frame_polytopes(tb, frame, floors)
        names = [p.name for p in polys]
        avoid = _stance_regions(frame, polys, stance)
        # (`before` and `after`, where the chain starts and ends, are near the foot too.)
        assert "door_right" in {names[i] for i in avoid} and names.index("door_left") not in avoid
        chain, _, _ = region_path(polys, np.array(start), np.array(end), avoid=avoid)
        assert [names[i] for i in chain] == ["before", "door_left", "after"], frame
        # The right foot's own regions are not avoided for it, and palms avoid nothing.
        assert not _stance_regions("right_foot", polys, stance)
        assert not _stance_regions("left_palm", polys, stance)
    # With no way around, the chain through the avoided region stays.
    a = _box_poly("a", [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    b = _box_poly("b", [0.8, 0.0, 0.0], [2.0, 1.0, 1.0])
    c = _box_poly("c", [1.8, 0.0, 0.0], [3.0, 1.0, 1.0])
    chain, _, _ = region_path([a, b, c], np.array([0.5, 0.5, 0.5]), np.array([2.5, 0.5, 0.5]), {1})
    assert chain == [0, 1, 2]


def test_reachable_sets_contain_sampled_and_standing_poses() -> None:
    tb = load_testbed("TiltedStairs")
    sets = reachable_sets(tb.joint_limits)
    _, pose = start_pose(tb, tb.start.base_xy)
    from cwbp_gym.robot.pinocchio_model import build_pinocchio_model

    model = build_pinocchio_model()
    data = model.createData()
    rng = np.random.default_rng(5)
    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    for f in REACH_FRAMES:
        assert sets[f].contains(pose[f] - pose["torso"]), f
        assert np.allclose(np.linalg.norm(sets[f].H, axis=1), 1.0)
    inside = 0
    for _ in range(50):  # random configurations near the sampled range: mostly inside
        q = pin.neutral(model)
        q[7:] = (lo + hi) / 2 + (hi - lo) / 2 * 0.8 * rng.uniform(-1, 1, len(lo))
        pin.framesForwardKinematics(model, data, q)
        T = data.oMf[model.getFrameId("torso")]
        for f in REACH_FRAMES:
            d = T.rotation.T @ (data.oMf[model.getFrameId(f)].translation - T.translation)
            inside += sets[f].contains(d, tol=1e-9)
    assert inside == 50 * len(REACH_FRAMES)
    assert g1.model_hash()  # the cache key's ingredient
