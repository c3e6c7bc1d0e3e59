"""Adapters of the `G1ConfinedTrack-*` envs to RL libraries: Stable-Baselines3 (flat policy
observation) and rsl-rl (batched `VecEnv` with `TensorDict` groups). Each module imports
its library only when used."""

from __future__ import annotations

from cwbp_gym.lazy import lazy_exports

__all__ = ["PolicyObservation", "RslRlVecEnv", "make_sb3_vec_env"]

_LAZY = {
    "PolicyObservation": "cwbp_gym.wrappers.sb3",
    "make_sb3_vec_env": "cwbp_gym.wrappers.sb3",
    "RslRlVecEnv": "cwbp_gym.wrappers.rsl_rl",
}


__getattr__ = lazy_exports(__name__, _LAZY)
