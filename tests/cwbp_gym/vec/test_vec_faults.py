"""Faults per world: a non-finite action is refused naming the world and joint; a world
that goes unstable is terminated and reset alone, counted, and leaves the others as they
would have been; MuJoCo Warp's buffer sizes come from the scene and an overflow is a
per-world fault."""

from __future__ import annotations

import pytest
import torch

from .conftest import BACKENDS, need_backend

B = 4


@pytest.mark.parametrize("backend", BACKENDS)
def test_non_finite_action_names_world_and_joint(make_vec, backend: str) -> None:
    vec = make_vec("Hole", B, backend, dr=False)
    a = torch.zeros(B, 27)
    a[2, 5] = float("nan")
    a[3, 26] = float("inf")
    with pytest.raises(ValueError, match=r"worlds \[2, 3\].*\[2, 5\], \[3, 26\]"):
        vec.step(a)
    with pytest.raises(ValueError, match="shape"):
        vec.step(torch.zeros(B, 26))
    qpos = vec.sim.qpos.clone()
    vec.step(torch.zeros(B, 27))  # nothing was stepped by the refused calls
    assert not torch.equal(vec.sim.qpos, qpos)


def _run(vec, inject: bool):
    for _ in range(3):
        vec.step(torch.zeros(B, 27))
    if inject:
        vec.sim.qvel[1, 6:] = float("nan")
    return vec.step(torch.zeros(B, 27))


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_unstable_world_is_reset_alone(make_vec, backend: str, monkeypatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    cfg = {"reset": {"random_phase": False}}
    ref = make_vec("Hole", B, backend, dr=False, config=cfg)
    vec = make_vec("Hole", B, backend, dr=False, config=cfg)
    _, r_ref, _, _, _ = _run(ref, inject=False)
    obs, reward, term, trunc, extras = _run(vec, inject=True)
    assert extras["sim_unstable"].tolist() == [False, True, False, False]
    assert term.tolist() == [False, True, False, False] and not trunc.any()
    assert extras["log"]["/sim/unstable_worlds"] == 1.0
    assert extras["log"]["/termination/sim_unstable"] == 1.0 and vec.unstable_count == 1
    assert float(reward[1]) == 0.0 and torch.isfinite(reward).all()
    for g in obs:
        assert torch.isfinite(obs[g]).all()
    # world 1 starts afresh at its plan's state; the others never noticed
    assert int(vec.episode_length_buf[1]) == 0 and int(vec.step_index[1]) == 0
    assert torch.isfinite(vec.sim.qpos).all() and torch.isfinite(vec.sim.qvel).all()
    keep = torch.tensor([0, 2, 3])
    torch.testing.assert_close(vec.sim.qpos[keep], ref.sim.qpos[keep], rtol=0, atol=1e-6)
    torch.testing.assert_close(reward[keep], r_ref[keep], rtol=0, atol=1e-5)
    _, reward, term, _, extras = vec.step(torch.zeros(B, 27))
    assert not extras["sim_unstable"].any() and float(reward[1]) > 0.0


def test_mujoco_auto_reset_counts_as_unstable(make_vec, monkeypatch, tmp_path) -> None:
    """MuJoCo resets a world whose acceleration is bad (huge but finite state): the
    rewound time marks it."""
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    vec = make_vec("Hole", B, "mujoco", dr=False)
    vec.step(torch.zeros(B, 27))
    vec.sim.qvel[2, 6:] = 1e12
    _, _, term, _, extras = vec.step(torch.zeros(B, 27))
    assert extras["sim_unstable"].tolist() == [False, False, True, False] and bool(term[2])


def test_warp_buffer_sizes_derive_from_the_scene_and_overflow_is_a_fault(make_vec) -> None:
    need_backend("warp")
    from cwbp_gym.vec.warp_backend import HEADROOM, WarpBackend, buffer_sizes

    vec = make_vec("Hole", 2, "warp", dr=False)
    states = [vec.template.reference(0).qpos[0]]
    nconmax, njmax = buffer_sizes(vec.template.model, states)
    assert vec.sim.nconmax >= nconmax and vec.sim.njmax >= njmax  # every plan state counted
    import mujoco

    d = mujoco.MjData(vec.template.model)
    d.qpos[:] = states[0]
    mujoco.mj_forward(vec.template.model, d)
    assert d.ncon > 0 and nconmax == max(16, HEADROOM * d.ncon)
    assert njmax == max(64, HEADROOM * d.nefc)
    # a world whose constraint rows reach njmax is reported unstable, the others not
    small = WarpBackend(vec.template.model, 2, device="cpu", nconmax=nconmax, njmax=d.nefc)
    ids = torch.arange(2)
    q = torch.as_tensor(states[0]).repeat(2, 1)
    small.reset(ids, q, torch.zeros(2, vec.template.model.nv), q[:, 7:])
    q[1, 2] += 0.5  # world 1 in the air: no contact rows
    small.reset(torch.tensor([1]), q[1:], torch.zeros(1, vec.template.model.nv), q[1:, 7:])
    bad = small.step(1)
    assert bad.tolist() == [True, False]
