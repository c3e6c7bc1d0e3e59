"""Termination terms (paper §IV-E: root falling, excessive tilt; plus torso contact and
simulation instability) and the truncation at guide exhaustion, as small pure functions."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cwbp_gym.envs.arrays import namespace

Array = Any  # a NumPy array, a number or a torch tensor (see `cwbp_gym.envs.arrays`)

__all__ = [
    "excessive_tilt",
    "guide_exhausted",
    "root_fall",
    "torso_contact",
    "unstable_warnings",
]


def root_fall(base_z: Array, ref_z: Array, max_drop: float) -> Array:
    """(...) the base is more than ``max_drop`` [m] below its reference height."""
    return ref_z - base_z > max_drop


def excessive_tilt(R: Array, R_ref: Array, max_tilt: float) -> Array:
    """(...) the angle between the base's and the reference's z axes (rotations
    (..., 3, 3)) exceeds ``max_tilt`` [rad]."""
    c = namespace(R).sum(R[..., :, 2] * R_ref[..., :, 2], axis=-1)
    return c < math.cos(max_tilt)


def torso_contact(found: Array, enabled: bool) -> Array:
    """(...) the torso touches the testbed: its contact sensor's ``found`` (...) > 0 (never
    when the term is switched off)."""
    return (found > 0) & enabled


def guide_exhausted(step: Array, n_steps: Array) -> Array:
    """The reference has no step left after ``step`` (truncation, not termination)."""
    return step >= n_steps


def unstable_warnings(counts: np.ndarray, names: tuple[str, ...]) -> list[str]:
    """Names of the MuJoCo warnings whose counters (mjNWARNING,) are non-zero."""
    return [n for n, c in zip(names, counts, strict=True) if c > 0]
