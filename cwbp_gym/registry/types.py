"""Typed, frozen views of the registry's testbeds and contact sequences.

Units: metres, radians, seconds; world frame x forward (direction of travel), z up.
Arrays are read-only numpy arrays; dataclasses holding arrays compare by identity.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from cwbp_gym.registry import geometry
from cwbp_gym.robot import g1

#: Planning-frame groups that free-space regions are assigned to.
FRAME_GROUPS: dict[str, tuple[str, ...]] = {
    "torso": (g1.TORSO_FRAME,),
    "hands": g1.PALM_FRAMES,
    "knees": g1.KNEE_FRAMES,
    "feet": g1.FOOT_FRAMES,
}

#: The ground plane ``z = 0`` is the obstacle named "floor" (it is not in `Testbed.obstacles`).
FLOOR = "floor"


@dataclass(frozen=True, kw_only=True, eq=False)
class Obstacle:
    """A convex solid: a box or a prism. ``vertices`` (m, 3) and ``A x <= b`` are in world."""

    name: str
    kind: Literal["box", "prism"]
    pos: np.ndarray  # (3,) origin of the local frame [m]
    rotation: np.ndarray  # (3, 3) local -> world
    size: np.ndarray | None  # (3,) box full extents [m]
    profile: np.ndarray | None  # (n, 2) prism cross-section in local (y, z) [m]
    length: float | None  # prism extrusion along local x [m]
    vertices: np.ndarray  # (m, 3) [m]
    A: np.ndarray  # (k, 3) outward unit normals
    b: np.ndarray  # (k,) [m]
    friction: float  # sliding friction coefficient of its contact surfaces
    rgba: tuple[float, float, float, float]

    def local_vertices(self) -> np.ndarray:
        """Vertices (m, 3) in the obstacle's local frame."""
        return (self.vertices - self.pos) @ self.rotation


@dataclass(frozen=True, kw_only=True, eq=False)
class ContactSurface:
    """A planar convex contact patch (the paper's segmentation layer)."""

    name: str
    obstacle: str  # the obstacle it lies on, or "floor"
    vertices: np.ndarray  # (n, 3), counter-clockwise about ``normal`` [m]
    normal: np.ndarray  # (3,) unit, pointing out of the obstacle into free space
    friction: float  # sliding friction coefficient

    def distance(self, point: np.ndarray) -> float:
        """Distance [m] of ``point`` (3,) to the patch (0 on it)."""
        return geometry.polygon_distance(np.asarray(point, float), self.vertices, self.normal)

    @property
    def centroid(self) -> np.ndarray:
        return self.vertices.mean(axis=0)


@dataclass(frozen=True, kw_only=True, eq=False)
class FreeRegion:
    """A convex obstacle-free polytope ``A x <= b`` that the frames of ``groups`` may use."""

    name: str
    A: np.ndarray  # (k, 3)
    b: np.ndarray  # (k,) [m]
    groups: tuple[str, ...]  # keys of FRAME_GROUPS
    vertices: np.ndarray  # (m, 3) [m]

    def contains(self, point: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(self.A @ np.asarray(point, float) <= self.b + tol))

    def frames(self) -> tuple[str, ...]:
        """Planning frames allowed in this region."""
        return tuple(f for g in self.groups for f in FRAME_GROUPS[g])


@dataclass(frozen=True, kw_only=True)
class SpawnDomain:
    """Base spawn box ``X_dom x Y_dom`` [m] (paper Table I, DR "Spawn Pos.")."""

    x: tuple[float, float]
    y: tuple[float, float]

    def corners(self) -> tuple[tuple[float, float], ...]:
        return tuple((x, y) for x in self.x for y in self.y)

    def contains(self, xy: tuple[float, float]) -> bool:
        return self.x[0] <= xy[0] <= self.x[1] and self.y[0] <= xy[1] <= self.y[1]


@dataclass(frozen=True, kw_only=True)
class NominalStart:
    """Base (pelvis) position in the plane and heading; the robot stands on ``ground_z``."""

    base_xy: tuple[float, float]  # [m]
    yaw: float  # [rad]
    ground_z: float  # [m]


@dataclass(frozen=True, kw_only=True)
class Station:
    """A passage cross-section: the plane ``x = x`` and the walking surface height there."""

    x: float  # [m]
    ground_z: float  # [m]


@dataclass(frozen=True, kw_only=True)
class ConfinementSpec:
    """How C_r = E_ca / A_ca is computed for a testbed (see `cwbp_gym.confinement`)."""

    direction: tuple[float, float, float]  # direction of travel (unit)
    stance: dict[str, float]  # joint angles [rad] of the nominal stance (others 0)
    stations: tuple[Station, ...]  # candidate narrowest passages; the smallest E_ca wins
    #: reference C_r for comparison only (the shipped testbeds: the paper's, §V); None: none
    paper_value: float | None = None


@dataclass(frozen=True, kw_only=True)
class RenderView:
    """Free camera for pictures: look-at point [m], distance [m], angles [deg]."""

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float


@dataclass(frozen=True, kw_only=True, eq=False)
class Testbed:
    """A confined-space testbed: geometry, contact surfaces, free space, start and spawn."""

    name: str
    description: str
    path: Path
    definition_hash: str  # sha256 of the definition file
    domain: tuple[np.ndarray, np.ndarray]  # free-space domain box (lo (3,), hi (3,)) [m]
    floor_friction: float
    obstacles: tuple[Obstacle, ...]
    surfaces: dict[str, ContactSurface]
    #: hand-written free regions (optional; a frame group with none gets computed ones)
    regions: tuple[FreeRegion, ...]
    spawn: SpawnDomain
    start: NominalStart
    confinement: ConfinementSpec
    joint_limits: dict[str, tuple[float, float]]  # overrides of URDF limits [rad]
    view: RenderView

    def obstacle(self, name: str) -> Obstacle:
        return {o.name: o for o in self.obstacles}[name]

    def regions_for(self, frame: str) -> tuple[FreeRegion, ...]:
        """Free regions a planning frame may use."""
        return tuple(r for r in self.regions if frame in r.frames())


@dataclass(frozen=True, kw_only=True, eq=False)
class ContactTarget:
    """A frame held in contact on a named surface during a phase."""

    frame: str
    surface: str
    position: np.ndarray  # (3,) contact point [m], on the surface
    normal: np.ndarray  # (3,) surface normal
    friction: float
    yaw: float  # heading about the normal [rad] (0: local x along world +x projected)
    from_start: bool  # True while the frame has not moved since the start pose

    @property
    def rotation(self) -> np.ndarray:
        """Contact frame (3, 3): z = surface normal, x = heading in the surface plane."""
        n = self.normal
        ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
        x0 = ref - (ref @ n) * n
        x0 /= np.linalg.norm(x0)
        y0 = np.cross(n, x0)
        x = np.cos(self.yaw) * x0 + np.sin(self.yaw) * y0
        return np.column_stack([x, np.cross(n, x), n])


@dataclass(frozen=True, kw_only=True, eq=False)
class Goal:
    """Where a moving frame must be at the end of a phase; with ``surface`` it makes contact
    there (and is held in the next phase)."""

    frame: str
    position: np.ndarray  # (3,) [m]
    surface: str | None = None
    from_knee_style: bool = False


@dataclass(frozen=True, kw_only=True)
class KneeStyle:
    """A knee modality: knee goal = foot goal + ``offset`` (left leg; y mirrored for right)."""

    name: str
    description: str
    offset: tuple[float, float, float]  # [m]

    def offset_for(self, knee: str) -> np.ndarray:
        o = np.array(self.offset, dtype=float)
        return o if knee.startswith("left_") else o * np.array([1.0, -1.0, 1.0])


@dataclass(frozen=True, kw_only=True, eq=False)
class Phase:
    """One contact phase: frames held in contact, frames held still, moving frames' goals."""

    index: int
    name: str
    duration: float  # [s]
    t_start: float  # [s] from the sequence start
    contacts: tuple[ContactTarget, ...]
    hold: tuple[str, ...]  # frames held still without environment contact (e.g. knees)
    goals: tuple[Goal, ...]

    @property
    def fixed(self) -> tuple[str, ...]:
        """Frames that do not move during the phase (contacts and held frames)."""
        return tuple(c.frame for c in self.contacts) + self.hold

    def contact(self, frame: str) -> ContactTarget | None:
        return next((c for c in self.contacts if c.frame == frame), None)

    def goal(self, frame: str) -> Goal | None:
        return next((g for g in self.goals if g.frame == frame), None)


@dataclass(frozen=True, kw_only=True, eq=False)
class Sequence:
    """A contact sequence (paper Table I) on a testbed, with one knee style applied."""

    name: str
    testbed: str
    description: str
    path: Path
    definition_hash: str  # sha256 of the definition file
    duration: float  # [s]
    phases: tuple[Phase, ...]
    knee_styles: dict[str, KneeStyle]
    knee_style: str  # the style whose knee goals are in ``phases``
    raw_phases: tuple[Phase, ...] = field(repr=False)  # phases without styled knee goals

    def with_knee_style(self, style: str) -> Sequence:
        """This sequence with the knee goals of ``style`` (a key of ``knee_styles``)."""
        from cwbp_gym.errors import RegistryError

        if style not in self.knee_styles:
            raise RegistryError(
                f"{self.path}: [knee_styles] unknown knee style {style!r}; "
                f"valid: {sorted(self.knee_styles)}"
            )
        return replace(
            self,
            knee_style=style,
            phases=tuple(_styled(p, self.knee_styles[style]) for p in self.raw_phases),
        )


def _styled(phase: Phase, style: KneeStyle) -> Phase:
    """Add knee goals from ``style`` where a foot moves and its knee is neither held nor given."""
    goals = list(phase.goals)
    for g in phase.goals:
        if g.frame.endswith("_foot"):
            knee = g.frame.replace("_foot", "_knee")
            if knee not in phase.fixed and phase.goal(knee) is None:
                pos = g.position + style.offset_for(knee)
                pos.setflags(write=False)
                goals.append(Goal(frame=knee, position=pos, from_knee_style=True))
    return replace(phase, goals=tuple(goals))
