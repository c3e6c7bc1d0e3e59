"""The G1's primitive collision models, as data (paper Fig. 4).

* `PROXY_SET` (Stage 2, Fig. 4a): one torso capsule and spheres at the palms, knees and
  ankles, each attached to a *planning frame* (`cwbp_gym.robot.g1.PLANNING_FRAMES`):
  Stage 2 moves these primitives with the frames' Bezier control points.
* `REFINED_SET` (Stage 3, Fig. 4b): joint-level capsules and spheres, a pelvis box and
  foot boxes, each attached to a *link*. The MuJoCo model uses these as its collision
  geometry (the foot boxes give the 6D foot contacts a 0.208 x 0.076 m support polygon).

Dimensions were fitted to the ``example-robot-data`` STL meshes: a capsule's radius is
the largest (or 99th-percentile, where stated) distance of its link's vertices to the
capsule's segment; ``tests/cwbp_gym/robot/test_collision_model.py`` re-checks every
primitive against the meshes.

Poses are in the parent frame: ``centre`` [m]; capsules are the segment ``a``–``b`` [m]
swept by ``radius`` [m]; boxes have half extents ``half`` [m] along their axes, the
columns of ``rotation`` (parent frame; identity: axis-aligned).

The hand is a box fitted to the rubber hand, and the palm's contact point (the planning
frame ``left_palm``/``right_palm``, `palm_pose`) is the centre of the box's palm face: a
palm held on a wall has the box flush with it, so planner, check and MuJoCo agree on
where the hand is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product
from typing import Literal

__all__ = [
    "PALM_TILT",
    "PROXY_SET",
    "REFINED_SET",
    "Box",
    "Capsule",
    "CollisionSet",
    "Primitive",
    "Sphere",
    "palm_pose",
]

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
IDENTITY: Matrix3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True, kw_only=True)
class Sphere:
    name: str
    parent: str  # link (refined set) or planning frame (proxy set)
    centre: tuple[float, float, float]
    radius: float
    kind: Literal["sphere"] = "sphere"


@dataclass(frozen=True, kw_only=True)
class Capsule:
    name: str
    parent: str
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float
    kind: Literal["capsule"] = "capsule"

    @property
    def centre(self) -> tuple[float, float, float]:
        return tuple((x + y) / 2.0 for x, y in zip(self.a, self.b, strict=True))  # type: ignore[return-value]

    @property
    def length(self) -> float:
        """Cylinder length L [m] (the segment's length)."""
        return sum((x - y) ** 2 for x, y in zip(self.a, self.b, strict=True)) ** 0.5


@dataclass(frozen=True, kw_only=True)
class Box:
    name: str
    parent: str
    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    rotation: Matrix3 = IDENTITY  # rows of the (3, 3) matrix whose columns are the box axes
    kind: Literal["box"] = "box"


Primitive = Sphere | Capsule | Box


@dataclass(frozen=True, kw_only=True)
class CollisionSet:
    """Primitives plus the self-collision pairs (by primitive name) to keep apart."""

    name: str
    attach: Literal["frame", "link"]
    primitives: tuple[Primitive, ...]
    self_pairs: tuple[tuple[str, str], ...]

    def by_name(self) -> dict[str, Primitive]:
        return {p.name: p for p in self.primitives}


def _mirror(p: Primitive) -> Primitive:
    """The right-side twin of a left-side primitive (y -> -y, left_ -> right_)."""
    flip = lambda v: (v[0], -v[1], v[2])  # noqa: E731
    name, parent = p.name.replace("left_", "right_"), p.parent.replace("left_", "right_")
    if isinstance(p, Sphere):
        return Sphere(name=name, parent=parent, centre=flip(p.centre), radius=p.radius)
    if isinstance(p, Capsule):
        return Capsule(name=name, parent=parent, a=flip(p.a), b=flip(p.b), radius=p.radius)
    # Reflect the axes (y -> -y) and flip the second one, so they stay right-handed.
    rot = tuple(
        (r[0], -r[1], r[2]) if i != 1 else (-r[0], r[1], -r[2]) for i, r in enumerate(p.rotation)
    )
    return Box(name=name, parent=parent, centre=flip(p.centre), half=p.half, rotation=rot)  # type: ignore[arg-type]


# --- The hand and its palm -----------------------------------------------------------
#: The rubber hand's fingers are moulded curled: a plane pressed on the hand's palm side
#: touches the heel of the palm and the fingertips together when its normal is turned
#: this far [rad] from the left hand link's −y towards its −x (the palm centre then stays
#: 1 cm short of the plane; at 0° only the fingertips touch, at 16° only the heel).
PALM_TILT = math.radians(14.0)
_C, _S = math.cos(PALM_TILT), math.sin(PALM_TILT)
#: The left hand box: its axes (x along the palm towards the fingertips, y = −z of the
#: link, z the palm's inward normal) and the extents of the hand mesh along them, to
#: 0.5 mm (fitted to ``example-robot-data``'s left_rubber_hand.STL, 9501 vertices).
_LEFT_HAND = Box(
    name="left_hand",
    parent="left_rubber_hand",
    centre=(0.0668, -0.0099, 0.0102),
    half=(0.0717, 0.0537, 0.0226),
    rotation=((_C, 0.0, _S), (-_S, 0.0, _C), (0.0, -1.0, 0.0)),
)


def palm_pose(side: Literal["left", "right"]) -> tuple[tuple[float, float, float], Matrix3]:
    """The palm frame in its hand link: ``(offset [m], rotation rows)``: the centre of the
    hand box's palm face, axes those of the box (z the palm's inward normal, as a sole
    frame's: along the surface normal when the palm is flat on a surface)."""
    box = _LEFT_HAND if side == "left" else _mirror(_LEFT_HAND)
    assert isinstance(box, Box)
    h = box.half[2]
    offset = tuple(c - h * row[2] for c, row in zip(box.centre, box.rotation, strict=True))
    return offset, box.rotation  # type: ignore[return-value]


def _with_mirrors(prims: tuple[Primitive, ...]) -> tuple[Primitive, ...]:
    return prims + tuple(_mirror(p) for p in prims if p.name.startswith("left_"))


# --- Stage 2 proxies (Fig. 4a) -------------------------------------------------------
_PROXY = _with_mirrors(
    (
        # Torso capsule about the torso frame, covering the torso mesh (r_max = 0.118).
        Capsule(
            name="torso", parent="torso", a=(0.005, 0.0, 0.06), b=(0.005, 0.0, 0.22), radius=0.118
        ),
        # Palm sphere about the palm point enclosing the rubber hand (its farthest vertex
        # is 7.9 cm away); Stage 2's frames are points, so it cannot turn with the hand.
        Sphere(name="left_palm", parent="left_palm", centre=(0.0, 0.0, 0.0), radius=0.080),
        # Knee sphere about the knee joint (the knee cap and the top of the shin).
        Sphere(name="left_knee", parent="left_knee", centre=(0.0, 0.0, 0.0), radius=0.06),
        # Ankle sphere about the foot's centre (99 % of the foot mesh, r_max = 0.108).
        Sphere(name="left_ankle", parent="left_foot", centre=(0.0, 0.0, 0.03), radius=0.107),
    )
)

PROXY_SET = CollisionSet(
    name="proxy",
    attach="frame",
    primitives=_PROXY,
    self_pairs=(
        ("torso", "left_palm"),
        ("torso", "right_palm"),
        ("torso", "left_knee"),
        ("torso", "right_knee"),
        ("left_palm", "right_palm"),
        ("left_palm", "left_knee"),
        ("right_palm", "right_knee"),
        ("left_palm", "right_knee"),
        ("right_palm", "left_knee"),
        ("left_knee", "right_knee"),
        ("left_ankle", "right_ankle"),
        ("left_knee", "right_ankle"),
        ("right_knee", "left_ankle"),
    ),
)

# --- Stage 3 refined bodies (Fig. 4b) --------------------------------------------------
_TRUNK = (
    Box(
        name="pelvis", parent="pelvis", centre=(0.0017, 0.0, -0.0749), half=(0.0598, 0.0679, 0.0775)
    ),
    Capsule(
        name="torso", parent="torso_link", a=(0.005, 0.0, 0.06), b=(0.005, 0.0, 0.22), radius=0.118
    ),
    Capsule(
        name="head", parent="torso_link", a=(0.004, 0.0, 0.39), b=(0.004, 0.0, 0.47), radius=0.081
    ),
)
_LEFT_LEG = (
    Capsule(
        name="left_hip",
        parent="left_hip_roll_link",
        a=(0.025, 0.0, -0.08),
        b=(0.025, 0.0, 0.0),
        radius=0.072,
    ),
    Capsule(
        name="left_thigh",
        parent="left_hip_yaw_link",
        a=(-0.01, 0.0, -0.03),
        b=(-0.075, 0.0, -0.18),
        radius=0.072,
    ),
    # Shin: 99th percentile (r_max = 0.079 is a single ridge of the knee cap).
    Capsule(
        name="left_shin",
        parent="left_knee_link",
        a=(0.0, 0.0, -0.03),
        b=(0.0, 0.0, -0.27),
        radius=0.074,
    ),
    Box(
        name="left_foot",
        parent="left_ankle_roll_link",
        centre=(0.0383, 0.0, -0.0058),
        half=(0.1041, 0.0379, 0.0296),
    ),
)
_LEFT_ARM = (
    Capsule(
        name="left_upper_arm",
        parent="left_shoulder_yaw_link",
        a=(0.0, 0.0, 0.0),
        b=(0.01, 0.0, -0.08),
        radius=0.049,
    ),
    Capsule(
        name="left_forearm",
        parent="left_elbow_link",
        a=(0.0, 0.0, -0.01),
        b=(0.1, 0.0, -0.01),
        radius=0.047,
    ),
    Capsule(
        name="left_wrist",
        parent="left_wrist_roll_link",
        a=(0.0, 0.0, 0.0),
        b=(0.03, 0.0, 0.0),
        radius=0.043,
    ),
    _LEFT_HAND,
)


def _refined_pairs() -> tuple[tuple[str, str], ...]:
    """Pairs that can meet: distal arm vs trunk and legs, arm vs arm, leg vs leg."""
    distal_l = ["left_forearm", "left_wrist", "left_hand"]
    distal_r = [n.replace("left_", "right_") for n in distal_l]
    legs_l = ["left_thigh", "left_shin", "left_foot"]
    legs_r = [n.replace("left_", "right_") for n in legs_l]
    trunk = ["pelvis", "torso", "head"]
    pairs: list[tuple[str, str]] = []
    for distal in (distal_l, distal_r):
        pairs += list(product(distal, trunk + legs_l + legs_r))
    pairs += list(product(distal_l, distal_r))
    pairs += list(product(legs_l, legs_r))
    return tuple(pairs)


REFINED_SET = CollisionSet(
    name="refined",
    attach="link",
    primitives=_with_mirrors(_TRUNK + _LEFT_LEG + _LEFT_ARM),
    self_pairs=_refined_pairs(),
)
