"""Per-world domain randomisation (Table I) through batched model fields, observation
noise, pushes, and the per-world reset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cwbp_gym.envs.config import BasePushConfig, HandPushConfig, NoiseConfig, RandomisationConfig
from cwbp_gym.envs.randomize import noise_scales

from .conftest import BACKENDS

N = 16


@pytest.mark.parametrize("backend", BACKENDS)
def test_model_draws_are_per_world_within_table_i(make_vec, backend: str) -> None:
    vec = make_vec("Hole", N, backend)
    dr, ix, sim = RandomisationConfig(), vec.index, vec.sim
    mu = sim.geom_friction[:, ix.env_geoms, 0].double().cpu()
    assert bool((mu == mu[:, :1]).all())  # one friction per world on every testbed geom
    mu = mu[:, 0]
    assert bool(((mu >= dr.friction[0]) & (mu <= dr.friction[1])).all())
    mass = sim.body_mass[:, ix.mass_bodies].double().cpu()
    alpha = mass / torch.as_tensor(vec.template._mass0)
    assert torch.allclose(alpha, alpha[:, :1], rtol=1e-6)  # one factor for all mass links
    alpha = alpha[:, 0]
    assert bool(((alpha >= dr.mass_scale[0]) & (alpha <= dr.mass_scale[1])).all())
    inertia = sim.body_inertia[:, ix.mass_bodies].double().cpu()
    torch.testing.assert_close(inertia, alpha[:, None, None] * torch.as_tensor(
        vec.template._inertia0), rtol=1e-6, atol=1e-9)  # fmt: skip
    # independent across worlds: distinct values, uncorrelated friction and mass draws
    assert len(set(mu.tolist())) == N and len(set(alpha.tolist())) == N
    assert abs(float(np.corrcoef(mu.numpy(), alpha.numpy())[0, 1])) < 0.8
    # a reset redraws only the reset worlds
    vec.reset_worlds(torch.tensor([3]))
    mu2 = sim.geom_friction[:, ix.env_geoms[0], 0].double().cpu()
    assert mu2[3] != mu[3] and torch.equal(mu2[torch.arange(N) != 3], mu[torch.arange(N) != 3])


@pytest.mark.parametrize("backend", BACKENDS)
def test_mass_scaling_reaches_the_physics(make_vec, backend: str) -> None:
    """mj_setConst ran per world: the subtree mass follows each world's draw, and two
    worlds at the same state but different draws move apart."""
    vec = make_vec("Hole", 2, backend, config={"randomisation": {
        "noise": None, "base_push": None, "hand_push": None, "spawn": False}})  # fmt: skip
    ids = torch.arange(2)
    vec.reset_worlds(
        ids, plan=torch.zeros(2, dtype=torch.long), step=torch.zeros(2, dtype=torch.long)
    )
    alpha = vec.sim.body_mass[:, vec.index.mass_bodies[0]] / vec.template._mass0[0]
    assert float(abs(alpha[0] - alpha[1])) > 1e-3
    robot = vec.template.model.body_rootid == vec.index.root
    for i in range(2):
        total = float(vec.sim.body_mass[i, robot].sum())
        if backend == "mujoco":
            subtree = vec.sim.batch.get_model(i).body_subtreemass[vec.index.root]
        else:
            import warp as wp

            subtree = float(wp.to_torch(vec.sim.m.body_subtreemass)[i, vec.index.root])
        assert subtree == pytest.approx(total, rel=1e-6)
    # the CoM (mass-weighted, divided by the subtree mass) lies among the robot's bodies
    com = vec.sim.subtree_com[:, vec.index.root].double()
    base = vec.sim.qpos[:, 0:3].double()
    assert float(torch.linalg.vector_norm(com - base, dim=1).max()) < 0.3
    for _ in range(10):
        vec.step(torch.zeros(2, 27))
    assert float((vec.sim.qpos[0] - vec.sim.qpos[1]).abs().max()) > 1e-6


@pytest.mark.parametrize("backend", BACKENDS)
def test_observation_noise_is_table_i_and_per_world(make_vec, backend: str) -> None:
    vec = make_vec("Hole", N, backend)
    obs, *_ = vec.step(torch.zeros(N, 27))
    diff = (obs["policy"] - obs["critic"][:, : vec.n_policy]).double().cpu()
    scale = noise_scales(NoiseConfig(), vec.nu)
    st = vec.observation_structure["policy"]
    names = ("base_lin_vel", "base_ang_vel", "projected_gravity", "joint_pos", "joint_vel")
    noisy = np.concatenate([np.arange(st[n].start, st[n].stop) for n in names])
    d = diff[:, noisy]
    assert bool((d.abs() <= torch.as_tensor(scale) + 1e-5).all())
    assert float(d.abs().max()) > 0.5 * scale.min()  # drawn, not zero
    # the errors built from the noisy measurement carry the same noise, negated
    q = st["joint_pos"].start
    torch.testing.assert_close(diff[:, st["joint_pos_error"]], -diff[:, q : q + 27],
                               rtol=0, atol=1e-4)  # fmt: skip
    clean = np.setdiff1d(np.arange(vec.n_policy), np.concatenate([noisy, np.r_[
        st["base_vel_error"].start : st["joint_vel_error"].stop]]))  # fmt: skip
    assert float(diff[:, clean].abs().max()) == 0.0
    # independent across worlds
    assert len({round(float(x), 7) for x in d[:, 0]}) == N


def test_pushes_follow_table_i(make_vec) -> None:
    """Base pushes change (x, y) velocity by at most (0.1, 0.4) m/s, hand pulses apply
    15-30 N on the palms, each world on its own schedule."""
    cfg = {"randomisation": {"noise": None, "friction": None, "mass_scale": None,
                             "base_push": {"interval": (0.04, 0.06)},
                             "hand_push": {"interval": (0.02, 0.04)}}}  # fmt: skip
    vec = make_vec("Hole", N, "mujoco", config=cfg)
    bp, hp = BasePushConfig(), HandPushConfig()
    hands = vec.index.hand_bodies
    saw_push = saw_force = 0
    for _ in range(8):
        before = vec.sim.qvel[:, 0:2].clone()
        due = vec.sim.time.clone() >= vec._next_push
        vec._disturb()
        dv = (vec.sim.qvel[:, 0:2] - before).abs()
        assert bool((dv[:, 0] <= bp.velocity[0] + 1e-12).all())
        assert bool((dv[:, 1] <= bp.velocity[1] + 1e-12).all())
        assert bool((dv[~due] == 0).all())
        saw_push += int((dv[due].sum(1) > 0).sum())
        f = torch.linalg.vector_norm(vec.sim.xfrc_applied[:, hands, 0:3], dim=-1)
        on = f > 0
        assert bool(((f[on] >= hp.force[0] - 1e-9) & (f[on] <= hp.force[1] + 1e-9)).all())
        saw_force += int(on.sum())
        vec.step(torch.zeros(N, 27))
    assert saw_push > N and saw_force > N


@pytest.mark.parametrize("backend", BACKENDS)
def test_per_world_reset(make_vec, backend: str) -> None:
    vec = make_vec("Hole", 4, backend, dr=False)
    for _ in range(5):
        vec.step(torch.zeros(4, 27))
    qpos, k = vec.sim.qpos.clone(), vec.step_index.clone()
    vec.reset_worlds(torch.tensor([2]), plan=torch.tensor([1]), step=torch.tensor([30]))
    keep = torch.tensor([0, 1, 3])
    assert torch.equal(vec.sim.qpos[keep], qpos[keep]) and torch.equal(
        vec.step_index[keep], k[keep]
    )
    want = vec.bank.fields["qpos"][1, 30].to(vec.sim.qpos.dtype)
    torch.testing.assert_close(vec.sim.qpos[2], want)
    assert int(vec.step_index[2]) == 30 and int(vec.plan[2]) == 1
    assert int(vec.episode_length_buf[2]) == 0 and float(vec.sim.time[2]) == 0.0


def test_rsi_and_spawn_are_per_world(make_vec) -> None:
    vec = make_vec("Hole", N, "mujoco")
    spawn = vec.template.testbed.spawn
    xy = vec.sim.qpos[:, 0:2]
    off = xy - vec.bank.fields["qpos"][vec.plan, vec.step_index, 0:2]
    start = vec.bank.start_xy[vec.plan] + off  # the spawn point, kept as an offset
    assert bool(((start[:, 0] >= spawn.x[0] - 1e-9) & (start[:, 0] <= spawn.x[1] + 1e-9)).all())
    assert bool(((start[:, 1] >= spawn.y[0] - 1e-9) & (start[:, 1] <= spawn.y[1] + 1e-9)).all())
    last = int(vec.bank.n_steps.max()) - 1 - round(vec.config.reset.tail / vec.dt)
    assert int(vec.step_index.max()) <= last and len(set(vec.step_index.tolist())) > N // 2


def test_shared_terms_agree_across_namespaces() -> None:
    """The one definition of each term gives the same numbers on NumPy rows (the single
    env) and on a torch batch (the batched env)."""
    from cwbp_gym.envs import randomize, rewards
    from cwbp_gym.envs.config import RewardConfig
    from cwbp_gym.envs.observations import obstacle_distance

    rng = np.random.default_rng(0)
    B = 5
    force, normal = rng.normal(0, 50, (B, 4, 3)), rng.normal(size=(B, 4, 3))
    active = rng.random((B, 4)) > 0.3
    A, b = rng.normal(size=(12, 3)), rng.normal(size=12)
    pts = rng.normal(size=(B, 7, 3))
    t = torch.as_tensor
    kw = {"q_err": rng.normal(0, 0.2, (B, 27)), "com_err": rng.normal(0, 0.05, (B, 3)),
          "ee_err": rng.normal(0, 0.05, (B, 18)), "force": force,
          "ref_force": rng.normal(0, 50, (B, 4, 3)), "normal": normal, "active": active,
          "has_forces": (rng.random(B) > 0.5) * 1.0, "hip_ema": rng.random(B),
          "pelvis_ema": rng.random(B), "action": rng.uniform(-1, 1, (B, 27)),
          "previous_action": rng.uniform(-1, 1, (B, 27)), "alive": np.ones(B)}  # fmt: skip
    batched = rewards.reward_terms(RewardConfig(), weight=340.0,
                                   **{k: t(v) for k, v in kw.items()})  # fmt: skip
    for i in range(B):
        row = rewards.reward_terms(RewardConfig(), weight=340.0,
                                   **{k: v[i] for k, v in kw.items()})  # fmt: skip
        for name, v in row.items():
            assert float(batched[name][i]) == pytest.approx(float(v), rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(
            obstacle_distance(t(pts), t(A), t(b), 4, 1.0)[i].numpy(),
            obstacle_distance(pts[i], A, b, 4, 1.0), rtol=1e-12)  # fmt: skip
    arm, com = rng.normal(size=(B, 3)), rng.normal(size=(B, 3))
    f = rng.normal(size=(B, 3))
    w = randomize.palm_wrench(t(f), t(arm), t(com)).numpy()
    np.testing.assert_allclose(w[:, 3:], np.cross(arm - com, f), rtol=1e-12)
    np.testing.assert_allclose(w[:, :3], f)
    # a pulse begins, acts until its end, is cleared after it; the next starts a gap later
    start, end, fz = np.array([0.0, 5.0]), np.zeros(2), np.zeros((2, 3))
    new = (np.ones((2, 3)), np.array([0.3, 0.3]), np.array([1.0, 1.0]))
    for now, acting in ((0.0, [True, False]), (0.2, [True, False]), (0.4, [False, False])):
        args = (start, end, fz, now >= start, new)
        start, end, fz, on = randomize.pulse_schedule(now, *args)
        tt = randomize.pulse_schedule(now, *[t(x) for x in args[:4]], tuple(t(x) for x in new))
        assert on.tolist() == acting == tt[3].tolist()
        np.testing.assert_array_equal(tt[1].numpy(), end)
    assert start.tolist() == [1.3, 5.0] and end.tolist() == [0.0, 0.0]
