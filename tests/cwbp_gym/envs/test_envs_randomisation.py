"""Domain randomisation stays inside Table I's ranges; the pseudo-inertia scaling keeps
each body's CoM and a physically valid inertia; dr=False turns every term off."""

from __future__ import annotations

import numpy as np
import pytest

from cwbp_gym.envs import randomize
from cwbp_gym.envs.config import BasePushConfig, HandPushConfig, NoiseConfig
from cwbp_gym.envs.registration import ENV_IDS


def test_samplers_stay_in_range() -> None:
    rng = np.random.default_rng(0)
    push = np.array([randomize.sample_push_velocity(rng, (0.1, 0.4)) for _ in range(2000)])
    assert np.all(np.abs(push) <= [0.1, 0.4]) and np.all(np.abs(push).max(0) > [0.09, 0.36])
    for _ in range(500):
        f, length = randomize.sample_hand_push(rng, HandPushConfig())
        assert 15.0 <= np.linalg.norm(f) <= 30.0 and 0.2 <= length <= 0.5
    scales = randomize.noise_scales(NoiseConfig(), 27)
    assert scales.shape == (63,) and set(np.round(scales, 3)) == {0.15, 0.05, 0.1}


def test_pseudo_inertia_scaling_keeps_com_and_validity(make_env) -> None:
    env = make_env(next(iter(ENV_IDS))).unwrapped
    m, bodies = env.model, env.index.mass_bodies
    ipos, iquat = m.body_ipos[bodies].copy(), m.body_iquat[bodies].copy()
    mass0, inertia0 = env._mass0, env._inertia0
    for alpha in (0.85, 1.0, 1.15):
        randomize.scale_mass_inertia(m, bodies, mass0, inertia0, alpha)
        np.testing.assert_array_equal(m.body_ipos[bodies], ipos)  # CoM unchanged
        np.testing.assert_array_equal(m.body_iquat[bodies], iquat)
        for b, mass, inertia in zip(bodies, mass0, inertia0, strict=True):
            assert m.body_mass[b] == pytest.approx(alpha * mass)
            I = m.body_inertia[b]
            np.testing.assert_allclose(I, alpha * inertia)
            assert np.all(I > 0) and np.all(I.sum() - I >= I)  # triangle inequality
            J = randomize.pseudo_inertia(m.body_mass[b], m.body_ipos[b], np.diag(I))
            J0 = randomize.pseudo_inertia(mass, m.body_ipos[b], np.diag(inertia))
            np.testing.assert_allclose(J, alpha * J0, rtol=1e-12)  # J <- alpha J
            assert np.linalg.eigvalsh(J).min() > 0  # physically consistent
    with pytest.raises(ValueError):
        randomize.scale_mass_inertia(m, bodies, mass0, inertia0, 0.0)


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_episode_draws_in_table_ranges(make_env, env_id: str) -> None:
    env = make_env(env_id).unwrapped
    ix, tb = env.index, env.testbed
    for seed in range(8):
        _, info = env.reset(seed=seed)
        assert 0.6 <= info["friction"] <= 0.9
        np.testing.assert_array_equal(env.model.geom_friction[ix.env_geoms, 0], info["friction"])
        ratio = env.model.body_mass[ix.mass_bodies] / env._mass0
        assert 0.85 <= ratio[0] <= 1.15 and np.allclose(ratio, ratio[0])  # one factor, jointly
        xy = info["spawn_xy"]
        assert tb.spawn.contains(tuple(xy))
        starts = env._starts[env._by_sequence[env.plans[info["plan_index"]].sequence]]
        dist = np.linalg.norm(starts - xy, axis=1)
        assert np.linalg.norm(env.plans[info["plan_index"]].initial_base_xy - xy) == dist.min()
        np.testing.assert_allclose(
            env.data.qpos[:2] - env._ref.qpos[info["step"], :2],
            xy - env.plans[info["plan_index"]].initial_base_xy,
        )


def test_pushes_and_noise(make_env) -> None:
    env = make_env(next(iter(ENV_IDS))).unwrapped
    obs, _ = env.reset(seed=0)
    s = env.observation_structure["policy"]
    pol, cri = obs["policy"].astype(float), obs["critic"].astype(float)
    for name, half in (
        ("base_lin_vel", 0.15),
        ("base_ang_vel", 0.15),
        ("projected_gravity", 0.05),
        ("joint_pos", 0.1),
        ("joint_vel", 0.1),
    ):
        d = pol[s[name]] - cri[s[name]]
        assert np.all(np.abs(d) <= half + 1e-5) and np.abs(d).max() > 0
    for err, meas in (("joint_pos_error", "joint_pos"), ("joint_vel_error", "joint_vel")):
        np.testing.assert_allclose(
            pol[s[err]] - cri[s[err]], -(pol[s[meas]] - cri[s[meas]]), atol=1e-5
        )  # errors see the same noisy measurement
    untouched = np.ones(len(pol), bool)
    for name in (
        "base_lin_vel",
        "base_ang_vel",
        "projected_gravity",
        "joint_pos",
        "joint_vel",
        "joint_pos_error",
        "joint_vel_error",
        "base_vel_error",
    ):
        untouched[s[name]] = False
    np.testing.assert_array_equal(pol[untouched], cri[: len(pol)][untouched])
    # a base push adds U(-0.1, 0.1) x U(-0.4, 0.4) m/s; a hand pulse 15-30 N at a palm
    d, rng = env.data, np.random.default_rng(1)
    for _ in range(20):
        env._next_push, env._pulse_start = 0.0, [0.0, 0.0]
        before = d.qvel[0:2].copy()
        env.disturb(rng)
        assert np.all(np.abs(d.qvel[0:2] - before) <= [0.1, 0.4])
        for h, body in enumerate(env.index.hand_bodies):
            assert 15.0 <= np.linalg.norm(d.xfrc_applied[body, :3]) <= 30.0
            assert 0.2 <= env._pulse_end[h] - d.time <= 0.5
    assert BasePushConfig().velocity == (0.1, 0.4)


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_dr_off(make_env, env_id: str) -> None:
    env = make_env(env_id, dr=False).unwrapped
    nominal_mass = env.model.body_mass.copy()
    nominal_friction = env.model.geom_friction.copy()
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs["policy"], obs["critic"][: len(obs["policy"])])
    np.testing.assert_array_equal(env.model.body_mass, nominal_mass)
    np.testing.assert_array_equal(env.model.geom_friction, nominal_friction)
    np.testing.assert_array_equal(info["spawn_xy"], env.plans[info["plan_index"]].initial_base_xy)
    for _ in range(60):
        obs, _, term, trunc, _ = env.step(np.zeros(27))
        assert not env.data.xfrc_applied.any()
        if term or trunc:
            break
