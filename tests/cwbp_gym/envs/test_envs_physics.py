"""Reset at the plan's state, one-step tracking, rewards summing to the reward,
terminations (falling, instability) and truncation at guide exhaustion."""

from __future__ import annotations

import numpy as np
import pytest

from cwbp_gym.envs.registration import ENV_IDS
from cwbp_gym.envs.rewards import REWARD_TERMS
from cwbp_gym.robot.state import pin_to_mj_qpos, pin_to_mj_qvel

IDS = list(ENV_IDS)
#: One policy step (20 ms) of physics from the plan's state: the standing posture sags
#: under gravity against the PD (no feed-forward torque) by ~1 mm at the base and
#: < 0.01 rad at the joints; a dynamic plan is tracked with the same one-step lag.
BASE_TOL, QUAT_TOL, JOINT_TOL = 2e-3, 1e-4, 2e-2


@pytest.mark.parametrize("env_id", IDS)
def test_reset_and_first_step_follow_the_plan(make_env, env_id: str) -> None:
    env = make_env(env_id, dr=False).unwrapped
    for seed in (0, 1):
        _, info = env.reset(seed=seed)
        plan, k0 = env.plans[info["plan_index"]], info["step"]
        knot = int(np.searchsorted(plan.t, k0 * env.dt - 1e-9))  # knots every 10 ms
        assert plan.t[knot] == pytest.approx(k0 * env.dt)
        np.testing.assert_allclose(env.data.qpos, pin_to_mj_qpos(plan.q[knot]), atol=1e-12)
        np.testing.assert_allclose(env.data.qvel, pin_to_mj_qvel(plan.q[knot], plan.v[knot]),
                                   atol=1e-12)  # fmt: skip
        _, _, term, trunc, info = env.step(np.zeros(27))
        assert not term and not trunc and info["step"] == k0 + 1
        want = pin_to_mj_qpos(plan.q[int(np.searchsorted(plan.t, (k0 + 1) * env.dt - 1e-9))])
        err = env.data.qpos - want
        assert np.abs(err[:3]).max() < BASE_TOL
        assert np.abs(err[3:7]).max() < QUAT_TOL
        assert np.abs(err[7:]).max() < JOINT_TOL


@pytest.mark.parametrize("env_id", IDS)
def test_reward_terms_sum_to_reward(make_env, env_id: str) -> None:
    env = make_env(env_id)
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(30):
        _, reward, term, trunc, info = env.step(rng.uniform(-1, 1, 27))
        terms = {k: v for k, v in info.items() if k.startswith("reward_")}
        assert set(terms) == {f"reward_{n}" for n in REWARD_TERMS}
        assert type(reward) is float and reward == pytest.approx(sum(terms.values()), abs=1e-12)
        assert type(term) is bool and type(trunc) is bool
        if term or trunc:
            env.reset()


def test_falls_terminate(make_env) -> None:
    env = make_env(IDS[0], dr=False)
    env.reset(seed=0, options={"step": 0})
    for _ in range(100):
        _, _, term, trunc, info = env.step(np.zeros(27))
        if term or trunc:
            break
    # the tracking PD alone does not hold the G1 up (cwbp_gym.robot.g1): it falls
    assert term and not trunc and (info["root_fall"] or info["excessive_tilt"])
    assert info["reward_alive"] == 0.0 and not info["sim_unstable"]


def test_guide_exhaustion_truncates(make_env) -> None:
    env = make_env(IDS[0], dr=False)
    env.reset(seed=0, options={"step": 97})  # plans have 100 steps
    results = [env.step(np.zeros(27)) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]
    assert all(r[2] is False for r in results) and results[-1][3] is True
    with pytest.raises(ValueError, match="step"):
        env.reset(options={"step": 100})


@pytest.mark.parametrize("env_id", IDS)
def test_instability_is_reported_not_hidden(make_env, env_id: str, monkeypatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    env = make_env(env_id, dr=False).unwrapped
    env.reset(seed=0)
    env.data.qvel[10] = np.inf  # MuJoCo would warn and silently reset to qpos0
    obs, reward, term, trunc, info = env.step(np.zeros(27))
    assert term and not trunc and info["sim_unstable"]
    assert "mjWARN_BADQVEL" in info["sim_warnings"]
    assert np.isfinite(obs["policy"]).all() and np.isfinite(reward)
    env.reset(seed=0)
    assert not env.warnings()  # a reset clears the counters


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("push", [(0.0, 2.5), (0.0, -2.5), (2.5, 0.0)])
def test_a_toppled_robot_terminates(make_env, env_id: str, push) -> None:
    """Pushed over (2.5 m/s at the base): on the stairs the robot leans on the steps with
    its base < 0.25 m low and < 0.8 rad tilted, which only the torso-contact term sees."""
    import mujoco

    env = make_env(env_id, dr=False).unwrapped
    env.reset(seed=0, options={"step": 0})
    env.data.qvel[0:2] = push
    mujoco.mj_forward(env.model, env.data)
    for _ in range(95):
        _, _, term, trunc, info = env.step(np.zeros(27))
        if term or trunc:
            break
    assert term and not trunc and not info["sim_unstable"]
    assert info["root_fall"] or info["excessive_tilt"] or info["torso_contact"]


def test_torso_contact_can_be_switched_off(make_env) -> None:
    env = make_env("G1ConfinedTrack-TiltedStairs-v0", dr=False,
                   config={"termination": {"torso_contact": False}}).unwrapped  # fmt: skip
    env.reset(seed=0, options={"step": 0})
    env.data.qvel[0:2] = (0.0, 2.5)
    touched = False
    for _ in range(95):
        _, _, term, _, info = env.step(np.zeros(27))
        assert not info["torso_contact"] and not term  # leaning on the steps, not ended
        touched |= env.data.sensordata[env.index.torso_adr] > 0
    assert touched
