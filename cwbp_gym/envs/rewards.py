"""Reward terms of Table II (``tab:residual-rewards``) as small pure functions.

Each is written over a leading batch shape (NumPy or torch, `cwbp_gym.envs.arrays`) and
returns the *unweighted* kernel value; `reward_terms` applies the weights of
`RewardConfig` and names every term as it appears in ``info`` (``reward_<name>``). The
reward is the plain sum of the weighted terms (not scaled by the time step).
"""

from __future__ import annotations

from typing import Any

from cwbp_gym.envs.arrays import namespace, relu
from cwbp_gym.envs.config import RewardConfig

Array = Any  # a NumPy array, a float or a torch tensor (see `cwbp_gym.envs.arrays`)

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


def gaussian(mean_sq_error: Array, sigma: float) -> Array:
    """``exp(-e² / σ²)`` of a mean squared error e² [unit²] and σ [unit]: 1 at zero error."""
    return namespace(mean_sq_error).exp(-mean_sq_error / (sigma * sigma))


def friction_cone_violation(
    force: Array, normal: Array, active: Array, mu: float, weight: float
) -> Array:
    """(...) Σ over planned contacts of ``(max(0, |f_t| - μ f_n) / (m g))²``: force
    (..., n, 3) [N] on the robot, normals (..., n, 3), active (..., n) bool, ``weight`` =
    m g [N]."""
    fn = (force * normal).sum(-1)  # [N] normal component
    ft = namespace(force).sqrt(relu((force * force).sum(-1) - fn * fn))
    hinge = relu(ft - mu * fn) / weight
    return (hinge * hinge * active).sum(-1)


def contact_ema(previous: Array, in_contact: Array, alpha: float) -> Array:
    """Saturating exponential moving average of a contact indicator (0/1 float), in
    [0, 1]: ``e ← e + α (1[contact] - e)`` with ``α = dt / τ``."""
    return previous + alpha * (in_contact - previous)


def action_l2(action: Array) -> Array:
    """``|a|²`` of the clipped residual (..., nu)."""
    return (action * action).sum(-1)


def action_rate_l2(action: Array, previous: Array) -> Array:
    """``|a_t - a_{t-1}|²``."""
    d = action - previous
    return (d * d).sum(-1)


def _mean_sq(x: Array, n: int) -> Array:
    return (x * x).sum(-1) / n


def reward_terms(
    cfg: RewardConfig,
    *,
    q_err: Array,
    com_err: Array,
    ee_err: Array,
    force: Array,
    ref_force: Array,
    normal: Array,
    active: Array,
    has_forces: Array,
    hip_ema: Array,
    pelvis_ema: Array,
    action: Array,
    previous_action: Array,
    alive: Array,
    weight: float,
) -> dict[str, Array]:
    """The weighted terms of Table II keyed ``reward_<name>`` (as in ``info``), each of
    the leading shape ``...``. Errors: joints ``q_err`` (..., nu) [rad], CoM (..., 3) [m],
    base-relative end effectors ``ee_err`` (..., 18) [m]; measured and planned contact
    forces (..., 4, 3) [N] on the robot (feet, then palms), planned normals and ``active``
    flags; ``has_forces`` (...) 0 where the plan has no forces (both force terms are 0);
    contact EMAs (...); residuals (..., nu); ``alive`` (...) 0/1; ``weight`` [N] m g."""
    df = force - ref_force
    foot_sq = _mean_sq(df[..., 0:2, :].reshape((*df.shape[:-2], 6)), 2)
    hand_sq = _mean_sq(df[..., 2:4, :].reshape((*df.shape[:-2], 6)), 2)
    cone = friction_cone_violation(force, normal, active, cfg.friction_cone_mu, weight)
    return {
        "reward_joint_pos": cfg.joint_pos_weight
        * gaussian(_mean_sq(q_err, q_err.shape[-1]), cfg.joint_pos_sigma),
        "reward_com_pos": cfg.com_weight * gaussian(_mean_sq(com_err, 1), cfg.com_sigma),
        "reward_ee_pos": cfg.ee_weight * gaussian(_mean_sq(ee_err, 6), cfg.ee_sigma),
        "reward_foot_force": cfg.contact_force_weight
        * gaussian(foot_sq, cfg.foot_force_sigma)
        * has_forces,
        "reward_hand_force": cfg.contact_force_weight
        * gaussian(hand_sq, cfg.hand_force_sigma)
        * has_forces,
        "reward_friction_cone": cfg.friction_cone_weight * cone,
        "reward_hip_contact": cfg.hip_contact_weight * hip_ema,
        "reward_pelvis_contact": cfg.pelvis_contact_weight * pelvis_ema,
        "reward_action": cfg.action_weight * action_l2(action),
        "reward_action_rate": cfg.action_rate_weight * action_rate_l2(action, previous_action),
        "reward_alive": cfg.alive_weight * alive,
    }
