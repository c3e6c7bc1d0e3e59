"""Stable-Baselines3: the policy group as a flat float32 `Box` observation.

>>> env = PolicyObservation(gymnasium.make("G1ConfinedTrack-Hole-v0"))
>>> vec = make_sb3_vec_env("G1ConfinedTrack-Hole-v0", n_envs=8)   # SubprocVecEnv
>>> stable_baselines3.PPO("MlpPolicy", vec)

SB3 has no asymmetric critic: its value network sees the policy observation too. The
critic group stays available in ``info["critic"]`` when ``keep_critic=True``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["PolicyObservation", "make_sb3_vec_env"]


class PolicyObservation(gym.ObservationWrapper):
    """Replace the ``Dict(policy, critic)`` observation by its ``policy`` Box (float32)."""

    def __init__(self, env: gym.Env, *, keep_critic: bool = False) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict) or "policy" not in space.spaces:
            raise ValueError(f"expected a Dict observation space with 'policy', got {space}")
        self.observation_space = space["policy"]
        self._keep_critic = keep_critic
        self._critic: np.ndarray | None = None

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        self._critic = observation.get("critic")
        return observation["policy"]

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        if self._keep_critic:
            info["critic"] = self._critic
        return obs, reward, terminated, truncated, info


def make_sb3_vec_env(
    env_id: str,
    n_envs: int = 1,
    *,
    seed: int | None = None,
    subprocess: bool = True,
    **env_kwargs: Any,
) -> Any:
    """An SB3 `VecEnv` of ``n_envs`` `PolicyObservation`-wrapped envs (``SubprocVecEnv``
    with the spawn-safe "forkserver" start method when ``subprocess``, else
    ``DummyVecEnv``); ``env_kwargs`` go to `gymnasium.make` (dataset=, config=, dr=...)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import cwbp_gym  # noqa: F401  (registers the ids in this process)

    return make_vec_env(
        env_id if ":" in env_id else f"cwbp_gym:{env_id}",  # subprocesses import cwbp_gym
        n_envs=n_envs,
        seed=seed,
        env_kwargs=env_kwargs,
        wrapper_class=PolicyObservation,
        vec_env_cls=SubprocVecEnv if subprocess else DummyVecEnv,
        vec_env_kwargs={"start_method": "forkserver"} if subprocess else None,
    )
