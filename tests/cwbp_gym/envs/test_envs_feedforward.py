"""``action.feedforward="plan"``: the plan's joint torques, clipped to the effort limits,
are added to the PD torque (single env here; the batched env in tests/cwbp_gym/vec)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from cwbp_gym.dataset import load_dataset
from cwbp_gym.envs.g1_confined_track import G1ConfinedTrackEnv
from cwbp_gym.errors import CwbpError

FF = {"action": {"feedforward": "plan"}}


def torqued(dataset, effort: np.ndarray):
    """The dev dataset with joint torques that vary in time and exceed some limits."""
    ds = load_dataset(str(dataset))
    plans = []
    for p in ds.plans:
        k = np.arange(p.n_knots - 1)[:, None]
        tau = 0.6 * effort * np.sin(0.05 * k + np.arange(len(effort)))
        tau[:, 0] = 1.5 * effort[0]  # beyond the limit: clipped
        plans.append(dataclasses.replace(p, tau=tau))
    return dataclasses.replace(ds, plans=tuple(plans))


def test_unknown_feedforward_is_refused(dev_dataset) -> None:
    with pytest.raises(ValueError, match=r"feedforward.*valid: \['none', 'plan'\]"):
        G1ConfinedTrackEnv(
            "Hole", dataset=str(dev_dataset), config={"action": {"feedforward": "x"}}
        )


def test_plan_torques_are_added_to_the_pd(dev_dataset) -> None:
    base = G1ConfinedTrackEnv("Hole", dataset=str(dev_dataset), dr=False)
    ds = torqued(dev_dataset, base.index.effort)
    env = G1ConfinedTrackEnv("Hole", dataset=ds, dr=False, config=FF)
    off = G1ConfinedTrackEnv("Hole", dataset=ds, dr=False)
    m, ix = env.model, env.index
    raw = mujoco.MjData(m)
    env.reset(seed=0, options={"plan": 0, "step": 3})
    off.reset(seed=0, options={"plan": 0, "step": 3})
    mujoco.mj_copyData(raw, m, env.data)
    a = np.full(27, 0.2)
    k = env._k
    ff = np.clip(env._ref.tau[k], -ix.effort, ix.effort)
    assert np.abs(ff[0]) == pytest.approx(ix.effort[0]) and np.abs(ff).max() > 1.0
    obs, *_ = env.step(a)
    off.step(a)
    np.testing.assert_array_equal(env.data.qfrc_applied[ix.act_dofs], ff)
    assert not off.data.qfrc_applied.any()
    # the same physics as raw MuJoCo with those generalised forces
    raw.ctrl[:] = env._ref.qpos[k + 1, 7:] + env.action_scale * a
    raw.qfrc_applied[ix.act_dofs] = ff
    for _ in range(env.config.sim.decimation):
        mujoco.mj_step(m, raw)
    np.testing.assert_array_equal(env.data.qpos, raw.qpos)
    assert np.abs(env.data.qpos - off.data.qpos).max() > 1e-4
    # the torque history holds the applied torque: PD plus feed-forward
    hist = env.observation_structure["critic"]["torque_history"]
    np.testing.assert_allclose(obs["critic"][hist][:27],
                               (env.data.actuator_force + ff) / ix.effort, atol=1e-6)  # fmt: skip


def test_plan_torques_hold_a_shipped_plan() -> None:
    """Replaying a shipped plan with zero residual, the base is ~18 cm off the plan after
    1 s with PD alone and ~3.3 cm with the plan's torques as feed-forward (cwbp-g1-v4's
    hole_step_on; 2.8-3.3 cm on its three Hole plans, 1.4 cm on cwbp-g1-v3's
    hole_step_over; MuJoCo's soft contacts are not the plan's rigid ones held on target)."""
    errors = {}
    for mode in ("none", "plan"):
        try:
            env = G1ConfinedTrackEnv("Hole", dr=False, config={"action": {"feedforward": mode}})
        except CwbpError as exc:
            pytest.skip(f"the shipped dataset is not usable here: {exc}")
        env.reset(seed=0, options={"plan": 0, "step": 0})
        for _ in range(50):
            env.step(np.zeros(27))
        errors[mode] = np.linalg.norm(env.data.qpos[:3] - env._ref.qpos[env._k, :3])
    assert errors["plan"] < 0.04 and 0.1 < errors["none"]
    assert errors["plan"] < 0.25 * errors["none"]
