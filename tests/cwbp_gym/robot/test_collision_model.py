"""Each collision primitive encloses its link's mesh; the collision sets are consistent."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cwbp_gym.robot import g1
from cwbp_gym.robot.collision_model import PROXY_SET, REFINED_SET, Box, Capsule, Sphere
from cwbp_gym.robot.meshes import link_vertices
from cwbp_gym.robot.mujoco_model import build_mujoco_model, standing_qpos

#: A primitive "encloses" a vertex within this tolerance [m].
TOL = 1e-3
#: Fraction of the link's vertices each refined primitive must enclose. 1.0 except where
#: the primitive is deliberately tighter than the mesh (documented in collision_model).
MIN_COVERED = {"torso": 0.99, "left_shin": 0.99, "right_shin": 0.99}
#: Primitives that cover only part of their link's mesh: the torso link carries the head
#: (fixed joint); the vertices above z = 0.32 m (torso-link frame) are the head's.
PART = {"torso": lambda v: v[:, 2] <= 0.32, "head": lambda v: v[:, 2] > 0.32}


def _inside(p, v: np.ndarray) -> np.ndarray:
    if isinstance(p, Sphere):
        return np.linalg.norm(v - np.asarray(p.centre), axis=1) <= p.radius + TOL
    if isinstance(p, Capsule):
        a, b = np.asarray(p.a), np.asarray(p.b)
        t = np.clip((v - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        return np.linalg.norm(v - (a + t[:, None] * (b - a)), axis=1) <= p.radius + TOL
    assert isinstance(p, Box)
    local = (v - np.asarray(p.centre)) @ np.asarray(p.rotation)  # coordinates on the box axes
    return np.all(np.abs(local) <= np.asarray(p.half) + TOL, axis=1)


@pytest.mark.parametrize("prim", REFINED_SET.primitives, ids=lambda p: p.name)
def test_refined_primitive_encloses_its_link_mesh(prim):
    verts = link_vertices(prim.parent)
    if prim.name in PART:
        verts = verts[PART[prim.name](verts)]
    covered = _inside(prim, verts).mean()
    assert covered >= MIN_COVERED.get(prim.name, 1.0), f"{prim.name}: {covered:.3f} covered"


def test_proxy_palms_and_ankles_enclose_hand_and_foot():
    by = PROXY_SET.by_name()
    for side in ("left", "right"):
        frame = g1.PLANNING_FRAMES[f"{side}_palm"]
        hand = link_vertices(frame.link) - np.asarray(frame.offset)
        assert _inside(by[f"{side}_palm"], hand).mean() == 1.0
        frame = g1.PLANNING_FRAMES[f"{side}_foot"]
        foot = link_vertices(frame.link) - np.asarray(frame.offset)
        assert _inside(by[f"{side}_ankle"], foot).mean() >= 0.99


@pytest.mark.parametrize("cset", [PROXY_SET, REFINED_SET], ids=lambda c: c.name)
def test_pairs_name_known_primitives_and_are_mirror_symmetric(cset):
    names = cset.by_name()
    assert len(names) == len(cset.primitives)
    pairs = {frozenset(p) for p in cset.self_pairs}
    assert len(pairs) == len(cset.self_pairs)
    for a, b in cset.self_pairs:
        assert a in names and b in names and a != b
        mirror = lambda n: n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")  # noqa: E731
        assert frozenset((mirror(a), mirror(b))) in pairs


def test_no_refined_self_pair_collides_when_standing():
    model = build_mujoco_model()
    data = mujoco.MjData(model)
    data.qpos[:] = standing_qpos(model)
    mujoco.mj_forward(model, data)
    fromto = np.zeros(6)
    for a, b in REFINED_SET.self_pairs:
        d = mujoco.mj_geomDistance(
            model, data, model.geom(f"col_{a}").id, model.geom(f"col_{b}").id, 1.0, fromto
        )
        assert d > 0.0, f"{a} and {b} overlap by {-d:.3f} m in the standing posture"
