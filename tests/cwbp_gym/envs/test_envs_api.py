"""API conformance of every registered env: Gymnasium's and SB3's checkers (warnings as
errors), seeded reproducibility, pickle and deepcopy, registration."""

from __future__ import annotations

import copy
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

from cwbp_gym.envs.registration import ENTRY_POINT, ENV_IDS

ALL_IDS = list(ENV_IDS)


def rollout(env: gym.Env, seed: int, steps: int = 50) -> list:
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [(obs, None, info)]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, 27).astype(np.float32))
        out.append((obs, reward, term, trunc, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, None, info))
    return out


def same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and np.isnan(a):
        return np.isnan(b)
    return a == b


def test_registered() -> None:
    for env_id, testbed in ENV_IDS.items():
        spec = gym.spec(env_id)
        assert spec.entry_point == ENTRY_POINT and spec.kwargs["testbed"] == testbed


def test_import_is_cheap() -> None:
    code = (
        "import sys, cwbp_gym, gymnasium; assert 'G1ConfinedTrack-Hole-v0' in "
        "gymnasium.registry; assert 'mujoco' not in sys.modules and 'h5py' not in "
        "sys.modules, 'registration imported heavy modules'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_gymnasium_check_env(make_env, env_id: str) -> None:
    env = make_env(env_id)
    assert env.spec.max_episode_steps == 100  # from the plans: 2 s at 50 Hz
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_sb3_check_env(make_env, env_id: str) -> None:
    from stable_baselines3.common.env_checker import check_env

    from cwbp_gym.wrappers import PolicyObservation

    env = make_env(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, warn=True)
        check_env(PolicyObservation(env.unwrapped), warn=True)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_seeded_rollout_reproduces(make_env, env_id: str) -> None:
    a, b = make_env(env_id), make_env(env_id)
    first = rollout(a, seed=7)
    assert same(first, rollout(b, seed=7))
    assert same(first, rollout(a, seed=7))  # the same env, reseeded
    assert not same(first, rollout(b, seed=8))


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_pickle_and_deepcopy(make_env, env_id: str) -> None:
    env = make_env(env_id).unwrapped
    env.reset(seed=3)
    for _ in range(5):
        env.step(np.full(27, 0.1))
    copies = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    action = np.full(27, -0.2)
    want = env.step(action)
    for c in copies:
        assert same(c.step(action), want)
        c.close()
