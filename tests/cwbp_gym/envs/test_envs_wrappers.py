"""SB3 (flat policy observation) and rsl-rl (TensorDict VecEnv) adapters."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from cwbp_gym.wrappers import PolicyObservation, RslRlVecEnv, make_sb3_vec_env

HOLE = "G1ConfinedTrack-Hole-v0"


def test_sb3_policy_observation(make_env) -> None:
    env = PolicyObservation(make_env(HOLE).unwrapped, keep_critic=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == (454,) and obs.dtype == np.float32
    obs, _, _, _, info = env.step(np.zeros(27))
    assert obs.shape == (454,) and info["critic"].shape == (482,)
    vec = make_sb3_vec_env(HOLE, n_envs=2, subprocess=False, seed=0, dataset=env.unwrapped
                           .dataset.source)  # fmt: skip
    try:
        assert vec.reset().shape == (2, 454)
        obs, rew, _, _ = vec.step(np.zeros((2, 27)))
        assert obs.shape == (2, 454) and rew.shape == (2,)
    finally:
        vec.close()


def test_rsl_rl_vec_env(dev_dataset) -> None:
    env = RslRlVecEnv(HOLE, num_envs=2, dataset=str(dev_dataset), config={"reset": {"tail": 0.1}})
    try:
        obs = env.get_observations()
        assert isinstance(obs, TensorDict) and obs.batch_size == torch.Size([2])
        assert obs["policy"].shape == (2, 454) and obs["critic"].shape == (2, 482)
        assert obs["policy"].dtype == torch.float32
        assert env.num_actions == 27 and env.max_episode_length == 100
        saw_done = False
        for _ in range(120):
            lengths = env.episode_length_buf.clone()
            obs, rew, dones, extras = env.step(torch.zeros(2, 27))
            assert rew.shape == (2,) and dones.dtype == torch.bool
            assert torch.isfinite(obs["policy"]).all()
            assert not (extras["time_outs"] & ~dones).any()
            assert "/reward/ee_pos" in extras["log"]
            assert (env.episode_length_buf[dones] == 0).all()
            assert (env.episode_length_buf[~dones] == lengths[~dones] + 1).all()
            saw_done |= bool(dones.any())
        assert saw_done  # the robot falls or the plan ends: episodes auto-reset
    finally:
        env.close()


@pytest.mark.slow
def test_sb3_subprocess_vec_env(dev_dataset) -> None:
    vec = make_sb3_vec_env(HOLE, n_envs=2, seed=0, dataset=str(dev_dataset))
    try:
        assert vec.reset().shape == (2, 454)
        vec.step(np.zeros((2, 27)))
    finally:
        vec.close()
