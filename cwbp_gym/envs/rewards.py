"""Reward terms of Table II (``tab:residual-rewards``) as small pure functions.

Each returns the *unweighted* kernel value; `reward_terms` applies the weights of
`RewardConfig` and names every term as it appears in ``info`` (``reward_<name>``). The
reward is the plain sum of the weighted terms (not scaled by the time step).
"""

from __future__ import annotations

import math

import numpy as np

from cwbp_gym.envs.config import RewardConfig

__all__ = [
    "REWARD_TERMS",
    "action_l2",
    "action_rate_l2",
    "contact_ema",
    "friction_cone_violation",
    "gaussian",
    "reward_terms",
]

#: Names of the weighted terms, in ``info`` as ``reward_<name>``.
REWARD_TERMS: tuple[str, ...] = (
    "joint_pos",
    "com_pos",
    "ee_pos",
    "foot_force",
    "hand_force",
    "friction_cone",
    "hip_contact",
    "pelvis_contact",
    "action",
    "action_rate",
    "alive",
)


def gaussian(mean_sq_error: float, sigma: float) -> float:
    """``exp(-e² / σ²)`` of a mean squared error e² [unit²] and σ [unit]: 1 at zero error."""
    return math.exp(-mean_sq_error / (sigma * sigma))


def friction_cone_violation(
    force: np.ndarray, normal: np.ndarray, active: np.ndarray, mu: float, weight: float
) -> float:
    """Σ over planned contacts of ``(max(0, |f_t| - μ f_n) / (m g))²``: force (n, 3) [N] on
    the robot, normals (n, 3), active (n,) bool, ``weight`` = m g [N]."""
    total = 0.0
    for f, n, on in zip(force.tolist(), normal.tolist(), active.tolist(), strict=True):
        if on:
            fn = f[0] * n[0] + f[1] * n[1] + f[2] * n[2]  # [N] normal component
            ft = math.sqrt(max(f[0] ** 2 + f[1] ** 2 + f[2] ** 2 - fn * fn, 0.0))
            hinge = max(ft - mu * fn, 0.0) / weight
            total += hinge * hinge
    return total


def contact_ema(previous: float, in_contact: bool, alpha: float) -> float:
    """Saturating exponential moving average of a contact indicator, in [0, 1]:
    ``e ← e + α (1[contact] - e)`` with ``α = dt / τ``."""
    return previous + alpha * (float(in_contact) - previous)


def action_l2(action: np.ndarray) -> float:
    """``|a|²`` of the clipped residual (nu,)."""
    return float(action @ action)


def action_rate_l2(action: np.ndarray, previous: np.ndarray) -> float:
    """``|a_t - a_{t-1}|²``."""
    d = action - previous
    return float(d @ d)


def reward_terms(
    cfg: RewardConfig,
    *,
    joint_sq: float,
    com_sq: float,
    ee_sq: float,
    foot_force_sq: float | None,
    hand_force_sq: float | None,
    cone: float,
    hip_ema: float,
    pelvis_ema: float,
    action: np.ndarray,
    previous_action: np.ndarray,
    alive: bool,
) -> dict[str, float]:
    """The weighted terms of Table II keyed ``reward_<name>`` (as in ``info``). ``*_sq`` are
    mean squared errors (joints [rad²], CoM and end effectors [m²], forces [N²]; None where
    the plan has no forces: the term is 0)."""
    return {
        "reward_joint_pos": cfg.joint_pos_weight * gaussian(joint_sq, cfg.joint_pos_sigma),
        "reward_com_pos": cfg.com_weight * gaussian(com_sq, cfg.com_sigma),
        "reward_ee_pos": cfg.ee_weight * gaussian(ee_sq, cfg.ee_sigma),
        "reward_foot_force": 0.0
        if foot_force_sq is None
        else cfg.contact_force_weight * gaussian(foot_force_sq, cfg.foot_force_sigma),
        "reward_hand_force": 0.0
        if hand_force_sq is None
        else cfg.contact_force_weight * gaussian(hand_force_sq, cfg.hand_force_sigma),
        "reward_friction_cone": cfg.friction_cone_weight * cone,
        "reward_hip_contact": cfg.hip_contact_weight * hip_ema,
        "reward_pelvis_contact": cfg.pelvis_contact_weight * pelvis_ema,
        "reward_action": cfg.action_weight * action_l2(action),
        "reward_action_rate": cfg.action_rate_weight * action_rate_l2(action, previous_action),
        "reward_alive": cfg.alive_weight * float(alive),
    }
