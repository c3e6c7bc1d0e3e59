"""Sim-to-sim: the batched env (each backend) against the single env from the same states
and controls with randomisation off, and its observation and reward terms against the
single env's at identical states."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cwbp_gym.envs.rewards import REWARD_TERMS

TESTBEDS = ["Hole", "ObstructedHole", "TiltedStairs"]
#: The issue's sim-to-sim tolerances after 25 policy steps (MuJoCo Warp is float32 and
#: integrates in its own order; `mujoco.batch` is bit-identical to `mj_step`).
BASE_TOL, JOINT_TOL = 0.01, 0.02
B = 3


def _start(vec, singles):
    """Worlds on plans (first, last, first) at steps (0, 5, 40); the single envs alike."""
    plans = torch.tensor([0, len(vec.plans) - 1, 0])
    steps = torch.tensor([0, 5, 40])
    vec.reset_worlds(torch.arange(B), plan=plans, step=steps)
    obs = [e.reset(seed=0, options={"plan": int(p), "step": int(k)})[0]
           for e, p, k in zip(singles, plans, steps, strict=True)]  # fmt: skip
    return obs, vec.observe()


@pytest.mark.parametrize(
    ("backend", "testbed"), [("mujoco", t) for t in TESTBEDS] + [("warp", "Hole")]
)
def test_25_steps_follow_the_single_env(make_vec, make_single, backend, testbed) -> None:
    vec = make_vec(testbed, B, backend, dr=False)
    singles = [make_single(testbed, dr=False) for _ in range(B)]
    _start(vec, singles)
    rng = np.random.default_rng(0)
    for _ in range(25):
        a = 0.3 * rng.uniform(-1, 1, (B, 27))
        _, reward, term, trunc, _ = vec.step(torch.as_tensor(a))
        for i, env in enumerate(singles):
            _, r, t, tr, _ = env.step(a[i])
            assert (bool(term[i]), bool(trunc[i])) == (t, tr) == (False, False)
            np.testing.assert_allclose(float(reward[i]), r, rtol=1e-4, atol=1e-4)
    for i, env in enumerate(singles):
        q = vec.sim.qpos[i].double().cpu().numpy()
        err = np.abs(q - env.data.qpos)
        if backend == "mujoco":  # the same C MuJoCo calls, bit for bit
            assert err.max() == 0.0
        assert np.linalg.norm(q[:3] - env.data.qpos[:3]) < BASE_TOL
        assert err[7:].max() < JOINT_TOL
        # the plan moved on: the comparison is not of two robots standing still
        assert int(vec.step_index[i]) == env._k


@pytest.mark.parametrize("testbed", TESTBEDS)
def test_terms_equal_the_single_env_at_identical_states(make_vec, make_single, testbed) -> None:
    vec = make_vec(testbed, B, "mujoco", dr=False)
    singles = [make_single(testbed, dr=False) for _ in range(B)]
    single_obs, vec_obs = _start(vec, singles)
    for i in range(B):
        for g in ("policy", "critic"):
            np.testing.assert_allclose(vec_obs[g][i].numpy(), single_obs[i][g], atol=1e-5)
    rng = np.random.default_rng(1)
    for _ in range(5):
        a = rng.uniform(-1, 1, (B, 27))
        obs, _, _, _, extras = vec.step(torch.as_tensor(a))
        for i, env in enumerate(singles):
            o, _, _, _, info = env.step(a[i])
            for g in ("policy", "critic"):
                np.testing.assert_allclose(obs[g][i].numpy(), o[g], atol=1e-5)
            assert set(extras["terms"]) == {f"reward_{n}" for n in REWARD_TERMS}
            for name, value in extras["terms"].items():
                assert float(value[i]) == pytest.approx(info[name], abs=1e-5), name
    # the terms are not trivially equal: the random residual is penalised
    assert float(extras["terms"]["reward_action_rate"].max()) < -1.0


def test_warp_observation_at_the_same_state(make_vec, make_single) -> None:
    vec = make_vec("Hole", B, "warp", dr=False)
    singles = [make_single("Hole", dr=False) for _ in range(B)]
    single_obs, vec_obs = _start(vec, singles)
    for i in range(B):  # float32 physics: equal to float32 rounding of the same state
        for g in ("policy", "critic"):
            np.testing.assert_allclose(vec_obs[g][i].numpy(), single_obs[i][g], rtol=1e-5,
                                       atol=1e-4)  # fmt: skip


@pytest.mark.parametrize("testbed", TESTBEDS)
def test_a_toppled_robot_terminates(make_vec, testbed) -> None:
    """Pushed over sideways (2.5 m/s): on the stairs the robot leans on the steps with its
    base neither low nor tilted enough for the fall terms; its torso touches them."""
    vec = make_vec(testbed, 2, "mujoco", dr=False)
    vec.reset_worlds(torch.arange(2), plan=torch.zeros(2, dtype=torch.long),
                     step=torch.zeros(2, dtype=torch.long))  # fmt: skip
    vec.sim.qvel[:, 0:2] = torch.tensor([[0.0, 2.5], [0.0, -2.5]], dtype=vec.sim.qvel.dtype)
    vec.sim.batch.forward()
    ended = torch.zeros(2, dtype=torch.bool)
    for _ in range(80):
        _, _, term, trunc, extras = vec.step(torch.zeros(2, 27))
        fell = extras["root_fall"] | extras["excessive_tilt"] | extras["torso_contact"]
        assert bool((term == fell).all()) and not bool(trunc.any())
        ended |= term
        if bool(ended.all()):
            break
    assert bool(ended.all())


@pytest.mark.parametrize("backend", ["mujoco", "warp"])
def test_feedforward_plan_matches_the_single_env(make_vec, make_single, dev_dataset,
                                                 backend) -> None:  # fmt: skip
    import dataclasses

    from cwbp_gym.dataset import load_dataset

    ds = load_dataset(str(dev_dataset))
    effort = make_single("Hole", dr=False).index.effort
    plans = tuple(dataclasses.replace(p, tau=0.3 * effort * np.cos(
        0.05 * np.arange(p.n_knots - 1)[:, None] + np.arange(27))) for p in ds.plans)  # fmt: skip
    ds = dataclasses.replace(ds, plans=plans)
    cfg = {"action": {"feedforward": "plan"}}
    vec = make_vec("Hole", B, backend, dr=False, config=cfg, dataset=ds)
    singles = [make_single("Hole", dr=False, config=cfg, dataset=ds) for _ in range(B)]
    off = make_single("Hole", dr=False, dataset=ds)
    _start(vec, singles)
    off.reset(seed=0, options={"plan": 0, "step": 0})
    for _ in range(10):
        vec.step(torch.zeros(B, 27))
        for env in singles:
            env.step(np.zeros(27))
        off.step(np.zeros(27))
    q = vec.sim.qpos[0].double().cpu().numpy()
    tol = 0.0 if backend == "mujoco" else 1e-4
    np.testing.assert_allclose(q, singles[0].data.qpos, rtol=0, atol=tol)
    assert np.abs(q[7:] - off.data.qpos[7:]).max() > 10 * tol + 1e-3  # the torques acted
