"""Convex reachable sets of the end-effector frames relative to the torso (Stage 1).

For each frame (feet, knees, palms) the set ``{p_frame − p_torso}`` over joint
configurations within limits is sampled with Pinocchio forward kinematics (torso frame
upright and yawed to the heading, so the set is expressed in world axes), and the sample
cloud is bounded by `REACH_FACETS` support planes of near-uniform directions, ``H d ≤ h``:
the Stage-1 constraint is ``H (p_frame − p_torso) ≤ h``. This polytope contains the convex
hull of the samples: an outer approximation of the (non-convex) reachable workspace, as in Stage 1.

Sets are cached on disk (``$CWBP_CACHE_DIR`` or ``~/.cache/cwbp``), keyed by the robot
model hash, the joint-limit overrides and the sampling settings.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from cwbp_gym.robot import g1

#: Support planes per reachable set: each costs one inequality per control point.
REACH_FACETS = 20

#: Frames with a reachable set (the torso is the reference).
REACH_FRAMES: tuple[str, ...] = (
    "left_foot",
    "right_foot",
    "left_knee",
    "right_knee",
    "left_palm",
    "right_palm",
)


@dataclass(frozen=True)
class ReachableSet:
    """``H d ≤ h`` with ``d = p_frame − p_torso`` [m] in world axes (torso upright)."""

    frame: str
    H: np.ndarray  # (k, 3) unit outward normals
    h: np.ndarray  # (k,) [m]

    def contains(self, d: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(self.H @ np.asarray(d) <= self.h + tol))


def _cache_dir() -> Path:
    root = os.environ.get("CWBP_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "cwbp"
    )
    return Path(root)


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` near-uniform unit directions (n, 3) on the sphere."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z**2)
    phi = np.pi * (1.0 + 5.0**0.5) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _support_polytope(points: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outer polytope ``{d : n_k · d ≤ max_j n_k · p_j}`` of the sample cloud."""
    return directions, (points @ directions.T).max(axis=0)


def compute_reachable_sets(
    joint_limits: dict[str, tuple[float, float]] | None = None,
    *,
    samples: int = 20000,
    seed: int = 0,
    shrink: float = 0.9,
    facets: int = REACH_FACETS,
) -> dict[str, ReachableSet]:
    """Sample ``samples`` configurations with joints uniform in their limits shrunk about
    the centre by ``shrink`` (keeps away from singular, fully stretched limbs); bound the
    samples by ``facets`` support planes of near-uniform directions."""
    from cwbp_gym.robot.pinocchio_model import build_pinocchio_model, set_joint_limits

    model = build_pinocchio_model()
    set_joint_limits(model, joint_limits or {})
    data = model.createData()
    lo, hi = model.lowerPositionLimit[7:].copy(), model.upperPositionLimit[7:].copy()
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * shrink
    rng = np.random.default_rng(seed)
    ids = {f: model.getFrameId(f) for f in (*REACH_FRAMES, "torso")}
    rel = {f: np.empty((samples, 3)) for f in REACH_FRAMES}
    q = pin.neutral(model)
    for k in range(samples):
        q[7:] = mid + half * rng.uniform(-1.0, 1.0, len(mid))
        pin.framesForwardKinematics(model, data, q)
        torso = data.oMf[ids["torso"]]
        for f in REACH_FRAMES:
            rel[f][k] = torso.rotation.T @ (data.oMf[ids[f]].translation - torso.translation)
    dirs = fibonacci_directions(facets)
    return {f: ReachableSet(f, *_support_polytope(rel[f], dirs)) for f in REACH_FRAMES}


def reachable_sets(
    joint_limits: dict[str, tuple[float, float]] | None = None, *, samples: int = 20000
) -> dict[str, ReachableSet]:
    """Cached `compute_reachable_sets`."""
    key = json.dumps(
        [g1.model_hash(), sorted((joint_limits or {}).items()), samples, 0, 0.9, REACH_FACETS]
    )
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    path = _cache_dir() / f"reachability-{digest}.npz"
    if path.is_file():
        with np.load(path) as z:
            return {f: ReachableSet(f, z[f"{f}_H"], z[f"{f}_h"]) for f in REACH_FRAMES}
    sets = compute_reachable_sets(joint_limits, samples=samples)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, **{f"{f}_{k}": getattr(s, k) for f, s in sets.items() for k in ("H", "h")})
    os.replace(tmp, path)
    return sets
