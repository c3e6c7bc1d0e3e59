"""The G1's visual meshes as vertex arrays (binary STL read with NumPy; no mesh library).

Used to fit and check the collision primitives (silhouettes come from MuJoCo's own mesh
vertices in `cwbp_gym.confinement`, convex hulls from ``scipy.spatial.ConvexHull``).
Why not ``trimesh``: reading the 35 G1 STL files (14.5 MB, 145 018 unique vertices) takes
5 ms here against 147 ms for ``trimesh.load(..., process=False)`` (plus 0.8 s to import
trimesh); the rest of `read_stl_vertices` (590 ms in all) is the exact duplicate-vertex
merge, which trimesh's own (``process=True``, 332 ms) replaces by a tolerance merge that
changes the vertex count. The core package so keeps no mesh dependency.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import numpy as np

from cwbp_gym.errors import RobotModelError
from cwbp_gym.robot import g1


def read_stl_vertices(path: Path) -> np.ndarray:
    """Unique vertices (n, 3) [m] of a binary STL file."""
    raw = Path(path).read_bytes()
    if len(raw) < 84:
        raise RobotModelError(f"{path}: not a binary STL file (too short)")
    n = int(np.frombuffer(raw, dtype="<u4", count=1, offset=80)[0])
    if len(raw) < 84 + 50 * n:
        raise RobotModelError(f"{path}: truncated binary STL ({n} triangles announced)")
    records = np.frombuffer(
        raw,
        dtype=np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]),
        count=n,
        offset=84,
    )
    return np.unique(records["v"].reshape(-1, 3).astype(np.float64), axis=0)


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(elem: ET.Element | None) -> tuple[np.ndarray, np.ndarray]:
    if elem is None:
        return np.eye(3), np.zeros(3)
    xyz = np.array([float(s) for s in elem.get("xyz", "0 0 0").split()])
    rpy = [float(s) for s in elem.get("rpy", "0 0 0").split()]
    return _rpy_matrix(*rpy), xyz


@cache
def _urdf() -> ET.Element:
    return ET.fromstring(g1.urdf_text())


def _own_vertices(link: str) -> list[np.ndarray]:
    node = _urdf().find(f"link[@name='{link}']")
    if node is None:
        raise RobotModelError(f"no link {link!r} in {g1.urdf_path()}")
    out = []
    for visual in node.findall("visual"):
        mesh = visual.find("geometry/mesh")
        if mesh is not None:
            rot, pos = _origin(visual.find("origin"))
            out.append(read_stl_vertices(Path(mesh.get("filename", ""))) @ rot.T + pos)
    return out


@cache
def link_vertices(link: str, *, with_fixed_children: bool = True) -> np.ndarray:
    """Visual-mesh vertices (n, 3) [m] of ``link`` in its own frame; with
    ``with_fixed_children`` also those of links welded to it by fixed joints."""
    parts = _own_vertices(link)
    if with_fixed_children:
        for joint in _urdf().findall("joint[@type='fixed']"):
            if joint.find("parent").get("link") == link:  # type: ignore[union-attr]
                child = joint.find("child").get("link")  # type: ignore[union-attr]
                rot, pos = _origin(joint.find("origin"))
                parts += [v @ rot.T + pos for v in [link_vertices(child)] if len(v)]
    return np.vstack(parts) if parts else np.zeros((0, 3))
