"""Confinement ratio ``C_r = E_ca / A_ca`` (Murphy 2014; paper §V), computed, never stored.

Definitions (ours; the paper does not give them):

* **A_ca** (robot): the area [m^2] of the bounding rectangle of the robot's *frontal
  silhouette*, i.e. of all visual-mesh vertices of the G1 posed by forward kinematics in
  the testbed's nominal stance (``[confinement.stance]``; unlisted joints at 0 rad),
  projected onto the plane normal to the direction of travel: width W (lateral extent)
  times height H (vertical extent). The meshes are the URDF's STL files as compiled by
  MuJoCo (``model.mesh_vert``, in each geom's frame).
* **E_ca** (void): at each declared station (the plane ``x = x_s`` of the narrowest
  passage), the free area [m^2] of the window ``y`` in the testbed domain's lateral extent
  and ``z`` in ``[ground_z, ground_z + H]`` -- the void the robot could occupy standing at
  that station -- minus every obstacle's cross-section in that plane (rasterised on a
  2 mm grid). The smallest station value is E_ca. Capping the window at the robot's own
  height makes an open-topped passage (a corridor) measure a width ratio, and a door
  lose the part of its opening the standing robot cannot use anyway.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import mujoco
import numpy as np

from cwbp_gym.registry.types import Station, Testbed
from cwbp_gym.robot import g1
from cwbp_gym.robot.mujoco_model import build_mujoco_spec

GRID = 0.002  # [m] raster step of the void cross-section


@dataclass(frozen=True, kw_only=True)
class Silhouette:
    """Bounding rectangle of the frontal silhouette [m]."""

    width: float
    height: float

    @property
    def area(self) -> float:
        """A_ca [m^2]."""
        return self.width * self.height


@dataclass(frozen=True, kw_only=True)
class Confinement:
    """C_r of one testbed, with its parts."""

    testbed: str
    e_ca: float  # [m^2]
    a_ca: float  # [m^2]
    silhouette: Silhouette
    station: Station  # the narrowest one
    paper_value: float | None  # the testbed's reference C_r, for comparison (None: none given)

    @property
    def ratio(self) -> float:
        return self.e_ca / self.a_ca


@cache
def _full_model() -> mujoco.MjModel:
    """The G1 with all 29 joints free (a stance may set any of them), no floor."""
    return build_mujoco_spec(locked=(), floor=False).compile()


def robot_vertices(stance: dict[str, float]) -> np.ndarray:
    """World positions (n, 3) [m] of every visual-mesh vertex, base at the origin with an
    identity orientation, joints at ``stance`` [rad] (others 0)."""
    model = _full_model()
    data = mujoco.MjData(model)
    data.qpos[3] = 1.0
    for joint, angle in stance.items():
        if joint not in g1.JOINT_NAMES:
            raise KeyError(joint)
        data.qpos[model.jnt_qposadr[model.joint(joint).id]] = angle
    mujoco.mj_kinematics(model, data)
    pts = []
    for gid in np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH):
        mid = model.geom_dataid[gid]
        start, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        local = model.mesh_vert[start : start + n]
        pts.append(data.geom_xpos[gid] + local @ data.geom_xmat[gid].reshape(3, 3).T)
    return np.vstack(pts)


def silhouette(
    stance: dict[str, float], direction: tuple[float, float, float] = (1, 0, 0)
) -> Silhouette:
    """Bounding rectangle of the robot's projection on the plane normal to ``direction``."""
    d = np.asarray(direction, dtype=float)
    lateral = np.cross([0.0, 0.0, 1.0], d)
    lateral /= np.linalg.norm(lateral)
    pts = robot_vertices(stance)
    return Silhouette(width=float(np.ptp(pts @ lateral)), height=float(np.ptp(pts[:, 2])))


def free_cross_section(testbed: Testbed, station: Station, height: float) -> float:
    """Free area [m^2] of the window at ``station`` up to ``height`` [m] above its ground."""
    y_lo, y_hi = float(testbed.domain[0][1]), float(testbed.domain[1][1])
    ys = np.arange(y_lo + GRID / 2, y_hi, GRID)
    zs = np.arange(station.ground_z + GRID / 2, station.ground_z + height, GRID)
    yy, zz = np.meshgrid(ys, zs, indexing="ij")
    pts = np.column_stack([np.full(yy.size, station.x), yy.ravel(), zz.ravel()])  # (N, 3)
    blocked = np.zeros(len(pts), dtype=bool)
    for obs in testbed.obstacles:
        blocked |= np.all(pts @ obs.A.T <= obs.b, axis=1)
    return float((~blocked).sum() * GRID * GRID)


def confinement(testbed: Testbed) -> Confinement:
    """C_r of ``testbed`` from its geometry and the robot model (definitions above)."""
    spec = testbed.confinement
    sil = silhouette(spec.stance, spec.direction)
    areas = [(free_cross_section(testbed, s, sil.height), s) for s in spec.stations]
    e_ca, station = min(areas, key=lambda a: a[0])
    return Confinement(
        testbed=testbed.name,
        e_ca=e_ca,
        a_ca=sil.area,
        silhouette=sil,
        station=station,
        paper_value=spec.paper_value,
    )
