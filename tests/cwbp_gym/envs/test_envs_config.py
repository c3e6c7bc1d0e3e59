"""`make_config`: Table values as defaults, nested overrides, clear errors."""

from __future__ import annotations

import dataclasses

import pytest

from cwbp_gym.envs.config import RandomisationConfig, TrackConfig, make_config


def test_defaults_are_the_papers_tables() -> None:
    cfg = make_config()
    assert (cfg.sim.timestep, cfg.sim.decimation, cfg.sim.control_dt) == (0.005, 4, 0.02)
    r = cfg.reward
    assert (r.joint_pos_sigma, r.joint_pos_weight, r.com_sigma, r.com_weight) == (0.3, 1, 0.05, 1.5)
    assert (r.ee_sigma, r.ee_weight, r.foot_force_sigma, r.hand_force_sigma) == (0.05, 2, 60, 20)
    assert (r.friction_cone_weight, r.hip_contact_weight, r.pelvis_contact_weight) == (-0.5, -1, -3)
    assert (r.action_weight, r.action_rate_weight, r.alive_weight) == (-0.05, -0.5, 0.5)
    d = cfg.randomisation
    assert d.mass_scale == (0.85, 1.15) and d.friction == (0.6, 0.9) and d.spawn
    assert d.base_push.velocity == (0.1, 0.4) and d.hand_push.force == (15, 30)
    assert d.hand_push.duration == (0.2, 0.5) and d.noise.base_lin_vel == 0.15
    assert len(cfg.action.scale) == 27 and all(0 < s < 1 for s in cfg.action.scale)


def test_overrides_and_dr_off() -> None:
    cfg = make_config({"reward": {"ee_weight": 3.0}, "sim": {"decimation": 2}}, dr=False)
    assert cfg.reward.ee_weight == 3.0 and cfg.sim.control_dt == 0.01
    assert cfg.randomisation == RandomisationConfig.off()
    assert make_config(TrackConfig(), dr=False).randomisation.noise is None
    with pytest.raises(ValueError, match="valid"):
        make_config({"reward": {"nope": 1}})
    with pytest.raises(TypeError):
        make_config(42)  # type: ignore[arg-type]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.reward.ee_weight = 1.0  # type: ignore[misc]


def test_config_reaches_the_env(make_env) -> None:
    env = make_env(
        "G1ConfinedTrack-Hole-v0",
        config={"action": {"scale": 0.1}, "observation": {"lookahead_steps": [0]}},
    )
    u = env.unwrapped
    assert (u.action_scale == 0.1).all() and u.observation_space["policy"].shape == (454 - 138,)
    assert u.metadata["render_fps"] == 50
