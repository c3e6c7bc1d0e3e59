"""Action fuzzing: clipping or a clear ValueError naming the offending indices, never a
NaN observation; the env stays usable after a refused action."""

from __future__ import annotations

import re

import numpy as np
import pytest

from cwbp_gym.envs.actions import validate_action
from cwbp_gym.envs.registration import ENV_IDS


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_action_fuzzing(make_env, env_id: str) -> None:
    env = make_env(env_id, dr=False)
    env.reset(seed=0)
    last = env.unwrapped.observation_structure["policy"]["last_action"]
    for value in (1.0, -1.0, 10.0, -10.0, 1e300):
        obs, reward, *_ = env.step(np.full(27, value))
        assert np.isfinite(obs["policy"]).all() and np.isfinite(obs["critic"]).all()
        assert np.isfinite(reward)
        np.testing.assert_array_equal(obs["policy"][last], np.clip(value, -1, 1))
    cases = {(3,): [3], (0, 26): [0, 26]}
    for idx, want in cases.items():
        for bad in (np.nan, np.inf, -np.inf):
            a = np.zeros(27)
            a[list(idx)] = bad
            with pytest.raises(ValueError, match=re.escape(f"indices {want}")):
                env.step(a)
    for shape in ((26,), (28,), (27, 1), (1, 27), ()):
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(shape))
    with pytest.raises(ValueError):
        env.step("not an action")
    obs, *_ = env.step(np.zeros(27, dtype=np.float32))  # still usable
    assert np.isfinite(obs["policy"]).all()


def test_validate_action_list_and_overflow() -> None:
    a = validate_action([0.5] * 27, 27)
    assert a.dtype == np.float64 and a[0] == 0.5
    big = validate_action(np.full(27, 1e308), 27)  # the sum overflows; entries are finite
    np.testing.assert_array_equal(big, 1.0)
