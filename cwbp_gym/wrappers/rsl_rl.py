"""rsl-rl: N envs as one `rsl_rl.env.VecEnv` with torch tensors.

`RslRlBatchedVecEnv` is the batched env (`cwbp_gym.vec.G1ConfinedTrackVecEnv`: all worlds
stepped together by `mujoco.batch` on the CPU cores or MuJoCo Warp on a GPU, tensors on the
device end to end); `RslRlVecEnv` runs N single envs in a Gymnasium sync or async vector
env (one process per env in async mode). Both behave alike:

Observations are a `TensorDict` with groups ``policy`` and ``critic`` (batch size N); use
``obs_groups = {"actor": ["policy"], "critic": ["critic"]}`` for the asymmetric critic.
Episodes reset automatically inside `step` (Gymnasium's same-step autoreset): the returned
observation of a finished env is its first observation of the next episode. ``dones`` is
terminated or truncated; ``extras["time_outs"]`` marks truncation at guide exhaustion (for
value bootstrapping); ``extras["log"]`` holds the mean of every reward term
(`RslRlBatchedVecEnv`: per-episode means of every term and episode end, and the count of
unstable worlds reset).

>>> env = RslRlBatchedVecEnv("G1ConfinedTrack-Hole-v0", num_envs=4096, device="cuda:0")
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

__all__ = ["RslRlBatchedVecEnv", "RslRlVecEnv", "testbed_of"]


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


def testbed_of(env_id: str, testbed: str | None = None) -> str:
    """The testbed of a registered ``G1ConfinedTrack-*`` id (``testbed`` for the id that
    takes it as an argument)."""
    import cwbp_gym  # noqa: F401  (registers the ids)

    name = gym.spec(env_id).kwargs.get("testbed", testbed)
    if name is None:
        raise ValueError(f"{env_id} takes the testbed as an argument: give testbed=NAME")
    return name


class RslRlBatchedVecEnv(VecEnv):
    """rsl-rl's `VecEnv` on the batched env: ``num_envs`` worlds of ``env_id`` on
    ``device`` ("cpu": `mujoco.batch` on all cores; "cuda:N": MuJoCo Warp); the other
    keywords are `cwbp_gym.vec.G1ConfinedTrackVecEnv`'s (``dataset``, ``config``, ``dr``,
    ``backend``, ``nthread``). ``episode_length_buf`` is the env's own counter (rsl-rl's
    ``init_at_random_ep_len`` spreads it; an episode is truncated at
    ``max_episode_length``)."""

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        *,
        device: str | torch.device = "cpu",
        seed: int | None = 0,
        testbed: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        from cwbp_gym.vec import G1ConfinedTrackVecEnv

        self.env = G1ConfinedTrackVecEnv(
            testbed_of(env_id, testbed), num_envs=num_envs, device=device, seed=seed,
            **env_kwargs,
        )  # fmt: skip
        self.num_envs = num_envs
        self.num_actions = self.env.nu
        self.device = self.env.device
        self.max_episode_length = self.env.max_episode_length
        plain = {k: v for k, v in env_kwargs.items() if isinstance(v, str | int | float | bool)}
        self.cfg = {"env_id": env_id, "num_envs": num_envs, "device": str(device),
                    "backend": self.env.backend_name, **plain}  # fmt: skip
        self._obs = self._to_tensordict(self.env.obs)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length_buf[:] = value.to(self.env.episode_length_buf.device)

    def _to_tensordict(self, obs: dict[str, torch.Tensor]) -> TensorDict:
        return TensorDict(dict(obs), batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._obs

    def reset(self, seed: int | None = None) -> tuple[TensorDict, dict]:
        self._obs = self._to_tensordict(self.env.reset(seed=seed))
        return self._obs, {}

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        obs, reward, terminated, truncated, extras = self.env.step(actions.detach())
        self._obs = self._to_tensordict(obs)
        log = {f"/reward/{k.removeprefix('reward_')}": v.mean() for k, v in extras["terms"].items()}
        log.update(extras["log"])
        return self._obs, reward, terminated | truncated, {"time_outs": truncated, "log": log}

    def close(self) -> None:
        self.env.close()
