"""Termination terms (paper §IV-E: root falling, excessive tilt; plus simulation
instability) and the truncation at guide exhaustion, as small pure functions."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["excessive_tilt", "guide_exhausted", "root_fall", "unstable_warnings"]


def root_fall(base_z: float, ref_z: float, max_drop: float) -> bool:
    """The base is more than ``max_drop`` [m] below its reference height."""
    return ref_z - base_z > max_drop


def excessive_tilt(R: np.ndarray, R_ref: np.ndarray, max_tilt: float) -> bool:
    """The angle between the base's and the reference's z axes exceeds ``max_tilt`` [rad]."""
    c = float(R[0, 2] * R_ref[0, 2] + R[1, 2] * R_ref[1, 2] + R[2, 2] * R_ref[2, 2])
    return c < math.cos(max_tilt)


def guide_exhausted(step: int, n_steps: int) -> bool:
    """The reference has no step left after ``step`` (truncation, not termination)."""
    return step >= n_steps


def unstable_warnings(counts: np.ndarray, names: tuple[str, ...]) -> list[str]:
    """Names of the MuJoCo warnings whose counters (mjNWARNING,) are non-zero."""
    return [n for n, c in zip(names, counts, strict=True) if c > 0]
