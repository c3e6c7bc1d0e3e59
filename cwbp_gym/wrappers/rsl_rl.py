"""rsl-rl: N envs as one `rsl_rl.env.VecEnv` with torch tensors.

Observations are a `TensorDict` with groups ``policy`` and ``critic`` (batch size N); use
``obs_groups = {"actor": ["policy"], "critic": ["critic"]}`` for the asymmetric critic.
Episodes reset automatically inside `step` (Gymnasium's same-step autoreset): the returned
observation of a finished env is its first observation of the next episode. ``dones`` is
terminated or truncated; ``extras["time_outs"]`` marks truncation at guide exhaustion (for
value bootstrapping); ``extras["log"]`` holds the mean of every reward term.

>>> env = RslRlVecEnv("G1ConfinedTrack-Hole-v0", num_envs=64, dataset="plans.h5")
>>> runner = OnPolicyRunner(env, train_cfg, log_dir, device="cpu")
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

__all__ = ["RslRlVecEnv"]


class RslRlVecEnv(VecEnv):
    """``num_envs`` copies of ``env_id`` (Gymnasium sync or async vector env underneath)."""

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        *,
        device: str | torch.device = "cpu",
        seed: int | None = 0,
        asynchronous: bool = False,
        **env_kwargs: Any,
    ) -> None:
        import cwbp_gym  # noqa: F401  (registers the ids)

        self.env = gym.make_vec(
            env_id,
            num_envs=num_envs,
            vectorization_mode="async" if asynchronous else "sync",
            vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
            **env_kwargs,
        )
        self.num_envs = num_envs
        self.num_actions = int(self.env.single_action_space.shape[0])
        self.device = torch.device(device)
        self.max_episode_length = int(max(self.env.get_attr("max_episode_steps")))
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self.cfg = {"env_id": env_id, "num_envs": num_envs, **env_kwargs}
        obs, _ = self.env.reset(seed=seed)
        self._obs = self._to_tensordict(obs)

    def _to_tensordict(self, obs: dict[str, np.ndarray]) -> TensorDict:
        return TensorDict(
            {k: torch.as_tensor(v, device=self.device) for k, v in obs.items()},
            batch_size=[self.num_envs],
            device=self.device,
        )

    def get_observations(self) -> TensorDict:
        return self._obs

    def reset(self, seed: int | None = None) -> tuple[TensorDict, dict]:
        obs, _ = self.env.reset(seed=seed)
        self.episode_length_buf.zero_()
        self._obs = self._to_tensordict(obs)
        return self._obs, {}

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        act = actions.detach().to("cpu", torch.float32).numpy()
        obs, reward, terminated, truncated, info = self.env.step(act)
        dones = np.logical_or(terminated, truncated)
        self.episode_length_buf += 1
        self.episode_length_buf[torch.as_tensor(dones, device=self.device)] = 0
        self._obs = self._to_tensordict(obs)
        log = {
            f"/reward/{k.removeprefix('reward_')}": float(np.mean(v))
            for k, v in info.items()
            if k.startswith("reward_") and not k.startswith("_")
        }
        extras = {
            "time_outs": torch.as_tensor(
                np.logical_and(truncated, ~terminated), device=self.device
            ),
            "log": log,
        }
        return (
            self._obs,
            torch.as_tensor(reward, dtype=torch.float32, device=self.device),
            torch.as_tensor(dones, device=self.device),
            extras,
        )

    def close(self) -> None:
        self.env.close()
