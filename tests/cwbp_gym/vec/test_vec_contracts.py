"""The interfaces of the batched env: rsl-rl's `VecEnv` (TensorDict groups, dones,
``time_outs``, ``log``, ``episode_length_buf``) and Gymnasium's vector entry point."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from cwbp_gym.envs.registration import ENV_IDS
from cwbp_gym.envs.rewards import REWARD_TERMS
from cwbp_gym.vec.env import TERMINATIONS

pytest.importorskip("rsl_rl")
from tensordict import TensorDict

from cwbp_gym.wrappers.rsl_rl import RslRlBatchedVecEnv

HOLE = "G1ConfinedTrack-Hole-v0"


def test_rsl_rl_vec_env_contract(dev_dataset) -> None:
    env = RslRlBatchedVecEnv(HOLE, 4, dataset=str(dev_dataset), config={"reset": {"tail": 0.1}})
    obs = env.get_observations()
    assert isinstance(obs, TensorDict) and obs.batch_size == torch.Size([4])
    assert obs["policy"].shape == (4, 454) and obs["critic"].shape == (4, 482)
    assert obs["policy"].dtype == torch.float32 and env.num_actions == 27
    assert env.max_episode_length == 100  # the dev plans' 2 s at 50 Hz
    ended, logged = 0, {}
    for _ in range(120):
        before = env.episode_length_buf.clone()
        obs, rew, dones, extras = env.step(torch.zeros(4, 27))
        assert rew.shape == (4,) and rew.dtype == torch.float32 and dones.dtype == torch.bool
        assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()
        assert bool((extras["time_outs"] <= dones).all())  # a time-out is a done
        assert torch.equal(env.episode_length_buf, torch.where(dones, 0, before + 1))
        assert {f"/reward/{n}" for n in REWARD_TERMS} <= set(extras["log"])
        ended += int(dones.sum())
        if dones.any():
            logged = extras["log"]
    # the PD alone does not hold the standing G1 for 2 s: episodes end and are logged
    assert ended > 0
    assert {f"/episode_reward/{n}" for n in REWARD_TERMS} <= set(logged)
    ends = sum(float(logged[f"/termination/{n}"]) for n in TERMINATIONS)
    assert ends >= 1.0 - 1e-6  # every ended episode has a cause (fall and tilt may coincide)
    assert float(logged["/episode/length"]) > 0
    env.close()


def test_init_at_random_episode_length_truncates_early(dev_dataset) -> None:
    """rsl-rl's ``init_at_random_ep_len`` writes ``episode_length_buf``; the env truncates
    at ``max_episode_length``, so the first episodes end spread out."""
    env = RslRlBatchedVecEnv(HOLE, 3, dataset=str(dev_dataset), dr=False,
                             config={"reset": {"random_phase": False}})  # fmt: skip
    env.episode_length_buf = torch.tensor([99, 98, 0])
    _, _, dones, extras = env.step(torch.zeros(3, 27))
    assert dones.tolist() == [True, False, False] and extras["time_outs"].tolist()[0]
    _, _, dones, _ = env.step(torch.zeros(3, 27))
    assert dones.tolist() == [False, True, False]
    env.close()


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_gymnasium_vector_entry_point(dev_dataset, env_id: str) -> None:
    vec = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point",
                       device="cpu", dataset=str(dev_dataset))  # fmt: skip
    single = gym.make(env_id, dataset=str(dev_dataset))
    try:
        assert vec.num_envs == 3 and vec.single_observation_space == single.observation_space
        assert vec.single_action_space == single.action_space
        assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
        obs, _ = vec.reset(seed=0)
        for g, space in vec.observation_space.items():
            assert tuple(obs[g].shape) == space.shape
            assert vec.observation_space[g].contains(obs[g].numpy())
        obs, rew, term, trunc, info = vec.step(np.zeros((3, 27), dtype=np.float32))
        assert rew.shape == (3,) and term.shape == trunc.shape == (3,)
        assert {f"reward_{n}" for n in REWARD_TERMS} <= set(info)
        total = sum(info[f"reward_{n}"] for n in REWARD_TERMS)
        torch.testing.assert_close(rew, total.float())
    finally:
        vec.close()
        single.close()


def test_gymnasium_final_observation_on_autoreset(dev_dataset) -> None:
    vec = gym.make_vec(HOLE, num_envs=2, vectorization_mode="vector_entry_point",
                       dataset=str(dev_dataset), dr=False,
                       config={"reset": {"random_phase": False}})  # fmt: skip
    vec.reset(seed=0)
    env = vec.env
    env.reset_worlds(torch.tensor([0]), step=torch.tensor([99]))
    obs, _, term, trunc, info = vec.step(np.zeros((2, 27)))
    assert trunc.tolist() == [True, False] and not term.any()
    assert info["_final_obs"].tolist() == [True, False]
    # the final observation is of the plan's last step, the returned one of a new episode
    prog = env.observation_structure["policy"]["phase_progress"]
    assert float(info["final_obs"]["policy"][0, prog.start]) == pytest.approx(1.0)
    assert float(obs["policy"][0, prog.start]) == pytest.approx(0.0)
    assert int(env.step_index[0]) == 0 and int(env.episode_length_buf[0]) == 0
    vec.close()


@pytest.mark.parametrize("backend", ["mujoco", "warp"])
def test_on_policy_runner_two_iterations(dev_dataset, tmp_path, backend: str) -> None:
    from rsl_rl.runners import OnPolicyRunner

    from .conftest import need_backend

    need_backend(backend)
    env = RslRlBatchedVecEnv(HOLE, 4, dataset=str(dev_dataset), backend=backend)
    mlp = {"class_name": "MLPModel", "hidden_dims": [16], "activation": "elu"}
    cfg = {"num_steps_per_env": 8, "save_interval": 1, "logger": "tensorboard",
           "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
           "algorithm": {"class_name": "PPO", "num_learning_epochs": 1, "num_mini_batches": 1},
           "actor": {**mlp, "distribution_cfg": {"class_name": "GaussianDistribution",
                                                 "init_std": 0.3}},
           "critic": mlp}  # fmt: skip
    runner = OnPolicyRunner(env, cfg, str(tmp_path), device="cpu")
    runner.learn(num_learning_iterations=2, init_at_random_ep_len=True)
    assert (tmp_path / "model_1.pt").exists()
    assert int(env.episode_length_buf.max()) < env.max_episode_length
    env.close()
