"""The residual action: validation (MuJoCo zeroes every control on one NaN, so a bad action
must fail loudly) and the joint targets it sets."""

from __future__ import annotations

from typing import Any

import numpy as np

from cwbp_gym.envs.arrays import namespace

__all__ = ["feedforward_torque", "joint_targets", "validate_action"]


def validate_action(action: object, nu: int) -> np.ndarray:
    """``action`` as a float64 (nu,) array clipped to [-1, 1].

    Raises ValueError naming the expected and given shape, or the indices of non-finite
    entries.
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action must be a ({nu},) array of numbers: {exc}") from None
    if a.shape != (nu,):
        raise ValueError(f"action has shape {a.shape}, expected ({nu},)")
    finite = np.isfinite(a)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise ValueError(
            f"action has non-finite entries at indices {bad.tolist()}: {a[bad].tolist()}"
        )
    return np.minimum(np.maximum(a, -1.0), 1.0)


def joint_targets(q_ref: Any, scale: Any, action: Any) -> Any:
    """``q_target = q_ref + scale * a`` [rad], (..., nu) (NumPy or torch)."""
    return q_ref + scale * action


def feedforward_torque(tau: Any, effort: Any) -> Any:
    """The plan's joint torques ``tau`` (..., nu) [N m] clipped to ±``effort`` (nu,)."""
    xp = namespace(tau)
    return xp.minimum(xp.maximum(tau, -effort), effort)
