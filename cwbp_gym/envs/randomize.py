"""Domain randomisation of Table I (``tab:dr-terms``) as small functions of a NumPy
``Generator`` (sampling) and of the model (application). Switched by `RandomisationConfig`.

Mass and inertia: a *pseudo-inertia* scaling. A body's pseudo-inertia
``J = [[Σ, h], [hᵀ, m]]`` (``Σ = ½ tr(Ī) 1 − Ī``, ``Ī`` the rotational inertia about the
body origin, ``h = m c``) is physically consistent iff ``J ≻ 0``; scaling ``J ← α J`` with
α > 0 keeps it so, scales the mass and the inertia about the CoM by α and leaves the CoM
``c = h / m`` unchanged. In MuJoCo terms: ``body_mass *= α``, ``body_inertia *= α``.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from cwbp_gym.envs.arrays import namespace
from cwbp_gym.envs.config import HandPushConfig, NoiseConfig
from cwbp_gym.registry import SpawnDomain

__all__ = [
    "closest_plan_index",
    "hand_push_force",
    "noise_scales",
    "palm_wrench",
    "pseudo_inertia",
    "pulse_schedule",
    "sample_hand_push",
    "sample_push_velocity",
    "sample_spawn",
    "sample_uniform",
    "scale_mass_inertia",
]


def sample_uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    """U(lo, hi)."""
    return float(rng.uniform(bounds[0], bounds[1]))


def sample_spawn(rng: np.random.Generator, domain: SpawnDomain) -> np.ndarray:
    """(2,) [m] base (x, y) uniform in ``X_dom × Y_dom``."""
    return np.array([rng.uniform(*domain.x), rng.uniform(*domain.y)])


def closest_plan_index(rng: np.random.Generator, starts: np.ndarray, xy: np.ndarray) -> int:
    """Index of the plan start (n, 2) nearest to ``xy``; ties (e.g. knee styles planned from
    one start) are broken uniformly at random."""
    dist = np.linalg.norm(starts - xy, axis=1)
    best = np.flatnonzero(dist <= dist.min() + 1e-9)
    return int(best[0] if len(best) == 1 else rng.choice(best))


def sample_push_velocity(rng: np.random.Generator, half_range: tuple[float, float]) -> np.ndarray:
    """(2,) [m/s] base (x, y) velocity change, U(-v_x, v_x) × U(-v_y, v_y)."""
    return rng.uniform(-1.0, 1.0, 2) * np.asarray(half_range)


def sample_hand_push(rng: np.random.Generator, cfg: HandPushConfig) -> tuple[np.ndarray, float]:
    """(force (3,) [N] of magnitude U(force) in a uniform random direction, duration [s])."""
    direction = rng.normal(size=3)
    return hand_push_force(direction, sample_uniform(rng, cfg.force)), sample_uniform(
        rng, cfg.duration
    )


def hand_push_force(direction: Any, magnitude: Any) -> Any:
    """(..., 3) [N]: ``magnitude`` (...) [N] along ``direction`` (..., 3), a standard normal
    draw (so the direction is uniform on the sphere); NumPy or torch."""
    norm = namespace(direction).sqrt((direction * direction).sum(-1))  # (...)
    scale = magnitude / (norm + (norm < 1e-12) * 1e-12)
    return direction * scale[..., None]


def pulse_schedule(
    t: Any, start: Any, end: Any, force: Any, begin: Any, new: tuple[Any, Any, Any]
) -> tuple[Any, Any, Any, Any]:
    """One step of the palms' push pulses (Table I), per hand (..., 2): a pulse ``begin``s
    where ``t`` [s] reached its ``start``, with the drawn ``new = (force (..., 2, 3) [N],
    duration [s], gap [s])``: it lasts the duration, the next starts the gap after it.
    Returns the updated ``(start, end, force, on)``, ``on`` where a pulse acts now (an
    ``end`` of 0 marks no pulse; a pulse that ran out is cleared)."""
    xp = namespace(start)
    new_force, length, gap = new
    start = xp.where(begin, t + length + gap, start)
    end = xp.where(begin, t + length, end)
    force = xp.where(begin[..., None], new_force, force)
    on = (t < end) & (end > 0.0)
    return start, xp.where(on | (end <= 0.0), end, 0.0), force, on


def palm_wrench(force: Any, point: Any, com: Any) -> Any:
    """(..., 6) ``[f, (p - c) × f]``: a force (..., 3) [N] at ``point`` (..., 3) [m] as the
    wrench at the body's CoM ``com`` (..., 3) (MuJoCo's ``xfrc_applied`` layout)."""
    r = point - com
    x, y, z = r[..., 0:1], r[..., 1:2], r[..., 2:3]
    fx, fy, fz = force[..., 0:1], force[..., 1:2], force[..., 2:3]
    cols = [force, y * fz - z * fy, z * fx - x * fz, x * fy - y * fx]
    return namespace(force).concatenate(cols, axis=-1)


def noise_scales(cfg: NoiseConfig, nu: int) -> np.ndarray:
    """(9 + 2 nu,) half-ranges of the measured vector ``[v_b, w_b, g, q, qd]``."""
    return np.concatenate(
        [
            np.full(3, cfg.base_lin_vel),
            np.full(3, cfg.base_ang_vel),
            np.full(3, cfg.projected_gravity),
            np.full(nu, cfg.joint_pos),
            np.full(nu, cfg.joint_vel),
        ]
    )


def pseudo_inertia(mass: float, com: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """(4, 4) pseudo-inertia of a body: ``mass`` [kg], ``com`` (3,) [m] and rotational
    inertia (3, 3) [kg m²] about the CoM, all in the body frame."""
    com = np.asarray(com, dtype=float)
    about_origin = inertia + mass * (com @ com * np.eye(3) - np.outer(com, com))
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(about_origin) * np.eye(3) - about_origin
    J[:3, 3] = J[3, :3] = mass * com
    J[3, 3] = mass
    return J


def scale_mass_inertia(
    model: mujoco.MjModel,
    bodies: np.ndarray,
    nominal_mass: np.ndarray,
    nominal_inertia: np.ndarray,
    scale: float,
) -> None:
    """Set ``bodies``' mass and principal inertia to ``scale`` × nominal (``J ← αJ``);
    the CoM (``body_ipos``) and inertia frame stay. Call `mujoco.mj_setConst` after."""
    if not scale > 0.0:
        raise ValueError(f"pseudo-inertia scale must be > 0, got {scale}")
    model.body_mass[bodies] = scale * nominal_mass
    model.body_inertia[bodies] = scale * nominal_inertia
