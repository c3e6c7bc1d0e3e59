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
swept by ``radius`` [m]; boxes are axis-aligned in the parent frame with ``half`` [m].
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product
from typing import Literal

__all__ = [
    "PROXY_SET",
    "REFINED_SET",
    "Box",
    "Capsule",
    "CollisionSet",
    "Primitive",
    "Sphere",
]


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
    return Box(name=name, parent=parent, centre=flip(p.centre), half=p.half)


def _with_mirrors(prims: tuple[Primitive, ...]) -> tuple[Primitive, ...]:
    return prims + tuple(_mirror(p) for p in prims if p.name.startswith("left_"))


# --- Stage 2 proxies (Fig. 4a) -------------------------------------------------------
_PROXY = _with_mirrors(
    (
        # Torso capsule about the torso frame, covering the torso mesh (r_max = 0.118).
        Capsule(
            name="torso", parent="torso", a=(0.005, 0.0, 0.06), b=(0.005, 0.0, 0.22), radius=0.118
        ),
        # Palm sphere enclosing the rubber hand (r_max = 0.078 about the palm centre).
        Sphere(name="left_palm", parent="left_palm", centre=(0.0, -0.002, 0.0), radius=0.079),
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
    Sphere(name="left_hand", parent="left_rubber_hand", centre=(0.066, -0.014, 0.01), radius=0.078),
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
