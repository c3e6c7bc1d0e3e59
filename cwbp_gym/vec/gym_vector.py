"""Gymnasium's vector API over `G1ConfinedTrackVecEnv`: the ``vector_entry_point`` of every
``G1ConfinedTrack-*`` id.

>>> vec = gymnasium.make_vec("G1ConfinedTrack-Hole-v0", num_envs=64,
...                          vectorization_mode="vector_entry_point", device="cpu")

Observations, rewards and flags are torch tensors on the env's device (batched spaces
describe their shapes); episodes reset inside `step` (``AutoresetMode.SAME_STEP``: the
finished worlds' last observations are in ``info["final_obs"]``, masked by
``info["_final_obs"]``). ``info`` also holds every reward term (``reward_<name>``, (B,))
and the termination flags.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import torch
from gymnasium.vector.utils import batch_space

from cwbp_gym.vec.env import G1ConfinedTrackVecEnv

__all__ = ["G1ConfinedTrackVectorEnv"]


class G1ConfinedTrackVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` worlds of the testbed's task; keyword arguments of
    `G1ConfinedTrackVecEnv` (``device``, ``backend``, ``dataset``, ``config``, ``dr`` ...)."""

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, testbed: str | None = None, **kwargs: Any) -> None:
        if testbed is None:
            from cwbp_gym.registry import list_testbeds

            raise ValueError(f"give testbed=NAME; valid: {list_testbeds()}")
        kwargs.pop("max_episode_steps", None)  # the env truncates at guide exhaustion
        self.env = G1ConfinedTrackVecEnv(testbed, num_envs=num_envs, **kwargs)
        self.num_envs = num_envs
        self.single_observation_space = self.env.single_observation_space
        self.single_action_space = self.env.single_action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.device = self.env.device

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """Reset every world (``options`` unused)."""
        del options
        return self.env.reset(seed=seed), {}

    def step(
        self, actions: Any
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        obs, reward, terminated, truncated, extras = self.env.step(torch.as_tensor(actions))
        info: dict[str, Any] = dict(extras["terms"])
        for key in ("root_fall", "excessive_tilt", "torso_contact", "sim_unstable"):
            info[key] = extras[key]
        if "final_obs" in extras:
            info["final_obs"] = extras["final_obs"]
            info["_final_obs"] = terminated | truncated
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self.env.close()
