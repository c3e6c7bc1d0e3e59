"""Gymnasium vector envs of every id: a SyncVectorEnv and an AsyncVectorEnv of 2 envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from cwbp_gym.envs.registration import ENV_IDS


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_vector_env_steps(dev_dataset, env_id: str, mode: str) -> None:
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, dataset=str(dev_dataset))
    try:
        obs, info = vec.reset(seed=0)
        assert obs["policy"].shape == (2, 454) and obs["critic"].shape == (2, 482)
        for _ in range(5):
            obs, reward, _, _, info = vec.step(vec.action_space.sample())
            assert reward.shape == (2,) and np.isfinite(obs["policy"]).all()
        assert "reward_ee_pos" in info and info["plan"].shape == (2,)
    finally:
        vec.close()
