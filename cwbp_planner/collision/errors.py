"""The collision package's error: invalid primitives, poses or solver failures."""

from __future__ import annotations

from cwbp_gym.errors import CwbpError

__all__ = ["CollisionError"]


class CollisionError(CwbpError):
    """A primitive, pose or pair is invalid, or the proximity problem has no usable answer."""
