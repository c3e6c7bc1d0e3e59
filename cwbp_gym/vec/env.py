"""`G1ConfinedTrackVecEnv`: the `G1ConfinedTrack-*` task for ``num_envs`` worlds at once,
torch tensors on one device end to end.

The task is the single env's (`cwbp_gym.envs.g1_confined_track`), not a variant: a
template single env supplies the scene, the dataset, the references, the configuration
and the observation layout, and every term comes from the same functions
(`observations.observe`, `rewards.reward_terms`, `terminations`, `actions`), written over
a leading world axis. Only the bookkeeping that holds per-world state (the disturbance
schedule, episode counters) is here, drawn with torch's generator on the device.

Backends: ``device="cpu"`` steps C MuJoCo on all cores (`mujoco.batch`), ``"cuda:N"``
MuJoCo Warp on that GPU; ``backend="warp"`` with ``device="cpu"`` runs MuJoCo Warp on a
CPU device (tests). Episodes reset per world inside `step` (same-step autoreset: the
returned observation of a finished world is its first of the next episode).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch

from cwbp_gym.dataset import Dataset
from cwbp_gym.envs import observations as obs_terms
from cwbp_gym.envs import randomize, rewards, terminations
from cwbp_gym.envs.actions import feedforward_torque, joint_targets
from cwbp_gym.envs.config import TrackConfig
from cwbp_gym.envs.g1_confined_track import G1ConfinedTrackEnv
from cwbp_gym.envs.rewards import REWARD_TERMS
from cwbp_gym.vec.backends import Backend, MujocoBatchBackend
from cwbp_gym.vec.plans import PlanBank

__all__ = ["BACKENDS", "TERMINATIONS", "G1ConfinedTrackVecEnv"]

BACKENDS: tuple[str, ...] = ("mujoco", "warp")
#: Episode ends counted in ``extras["log"]`` (fractions of the episodes that ended).
TERMINATIONS: tuple[str, ...] = (
    "root_fall",
    "excessive_tilt",
    "torso_contact",
    "sim_unstable",
    "time_out",
)


@contextlib.contextmanager
def _device_scope(device: torch.device, stream: Any) -> Iterator[None]:
    """No autograd; on a CUDA device torch runs on the physics' stream (``stream``: MuJoCo
    Warp's, as a torch stream), ordered after the caller's stream on entry and before it
    on exit, without a host synchronisation; on the CPU one torch thread for the env's
    small tensor ops, since the cores belong to the physics threads and torch's pool
    contending with them costs several times the physics (measured on 2 cores: 8.8x raw
    stepping with torch's default threads, 1.5x with one). The caller's settings are
    restored on exit."""
    if device.type == "cuda":
        caller = torch.cuda.current_stream(device)
        if stream is None:
            with torch.no_grad():
                yield
            return
        stream.wait_stream(caller)
        with torch.cuda.stream(stream), torch.no_grad():
            yield
        caller.wait_stream(stream)
        return
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.no_grad():
            yield
    finally:
        torch.set_num_threads(n)


#: Reference fields the observation, rewards and terminations read at a world's step.
_MEASURED = (*obs_terms.REFERENCE_KEYS, "qpos", "rot", "force", "normal", "active")


def _uniform(
    gen: torch.Generator, lo: float, hi: float, shape: tuple[int, ...], like: torch.Tensor
):
    return lo + (hi - lo) * torch.rand(shape, generator=gen, device=like.device, dtype=like.dtype)


class G1ConfinedTrackVecEnv:
    """``num_envs`` worlds of ``G1ConfinedTrack-<testbed>-v0``.

    Arguments are the single env's (``dataset``, ``sequence``, ``config``, ``dr``) plus
    ``num_envs``, ``device`` ("cpu" or "cuda:N"), ``backend`` ("mujoco" or "warp";
    default: "mujoco" on the CPU, "warp" on CUDA), ``seed`` and ``nthread`` (threads of
    `mujoco.batch`, 0: all cores).

    Attributes: ``observation_terms`` and ``observation_structure`` (the single env's),
    ``episode_length_buf`` (B,) policy steps since each world's reset,
    ``max_episode_length`` (the longest plan's steps; an episode is also truncated there),
    ``plan`` (B,) and ``step_index`` (B,) each world's plan and reference step.
    """

    def __init__(
        self,
        testbed: str,
        *,
        num_envs: int,
        device: str | torch.device = "cpu",
        backend: str | None = None,
        dataset: str | os.PathLike[str] | Dataset | None = None,
        sequence: str | None = None,
        config: TrackConfig | dict | None = None,
        dr: bool = True,
        seed: int | None = 0,
        nthread: int = 0,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        device = torch.device(device)
        backend = backend or ("warp" if device.type == "cuda" else "mujoco")
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; valid: {list(BACKENDS)}")
        if backend == "mujoco" and device.type != "cpu":
            raise ValueError(f"backend 'mujoco' runs on the CPU, not {device}")
        self.template = t = G1ConfinedTrackEnv(
            testbed, dataset=dataset, sequence=sequence, config=config, dr=dr
        )
        self.config, self.index, self.plans = t.config, t.index, t.plans
        self.num_envs, self.nu, self.dt = num_envs, t.nu, t.dt
        self.observation_terms, self.observation_structure = (
            t.observation_terms,
            t.observation_structure,
        )
        self.single_observation_space, self.single_action_space = (
            t.observation_space,
            t.action_space,
        )
        self.backend_name = backend
        self.sim: Backend = self._make_backend(backend, device, nthread)
        self.device, self.dtype = self.sim.device, self.sim.dtype
        self.bank = PlanBank.build(t, self.device, self.dtype)
        self.max_episode_length = int(self.bank.n_steps.max())
        self._setup_constants()
        self._gen = torch.Generator(device=self.device)
        self._gen.manual_seed(0 if seed is None else seed)
        B, dev = num_envs, self.device
        self.plan = torch.zeros(B, dtype=torch.long, device=dev)
        self.step_index = torch.zeros(B, dtype=torch.long, device=dev)
        self.episode_length_buf = torch.zeros(B, dtype=torch.long, device=dev)
        self.unstable_count = 0  # worlds terminated by instability since construction
        # per-world sums of each reward term over the running episode, REWARD_TERMS order
        self._episode_sums = torch.zeros(len(REWARD_TERMS), B, dtype=self.dtype, device=dev)
        H = self.config.observation.torque_history
        self._action = torch.zeros(B, self.nu, device=dev, dtype=self.dtype)
        self._torques = torch.zeros(B, H, self.nu, device=dev, dtype=self.dtype)
        self._hip = torch.zeros(B, device=dev, dtype=self.dtype)
        self._pelvis = torch.zeros(B, device=dev, dtype=self.dtype)
        self._next_push = torch.full((B,), math.inf, device=dev, dtype=self.dtype)
        self._pulse_start = torch.full((B, 2), math.inf, device=dev, dtype=self.dtype)
        self._pulse_end = torch.zeros(B, 2, device=dev, dtype=self.dtype)
        self._pulse_force = torch.zeros(B, 2, 3, device=dev, dtype=self.dtype)
        self.reset(seed=seed)

    # -- construction -----------------------------------------------------------------------
    def _make_backend(self, backend: str, device: torch.device, nthread: int) -> Backend:
        model = self.template.model
        if backend == "mujoco":
            return MujocoBatchBackend(model, self.num_envs, nthread=nthread)
        from cwbp_gym.vec.warp_backend import WarpBackend, buffer_sizes

        states = (
            self.template.reference(i).qpos[k]
            for i in range(len(self.plans))
            for k in range(0, self.template.reference(i).n_steps + 1, 10)
        )
        nconmax, njmax = buffer_sizes(model, states)
        name = "cpu" if device.type == "cpu" else f"cuda:{device.index or 0}"
        return WarpBackend(model, self.num_envs, device=name, nconmax=nconmax, njmax=njmax)

    def _setup_constants(self) -> None:
        t, ix, dev, dt = self.template, self.index, self.device, self.dtype
        self.action_scale = torch.as_tensor(t.action_scale, device=dev, dtype=dt)
        self.effort = torch.as_tensor(ix.effort, device=dev, dtype=dt)
        self.act_dofs = torch.as_tensor(ix.act_dofs, device=dev)
        self.frame_sites = torch.as_tensor(ix.frame_sites, device=dev)
        self.hand_bodies = torch.as_tensor(ix.hand_bodies, device=dev)
        self.hand_sites = torch.as_tensor(ix.hand_sites, device=dev)
        self.obstacle = (
            torch.as_tensor(ix.obstacle_A, device=dev, dtype=dt),
            torch.as_tensor(ix.obstacle_b, device=dev, dtype=dt),
            ix.n_faces,
            self.config.observation.obstacle_range,
        )
        dims = {g: sum(x.size for x in terms) for g, terms in self.observation_terms.items()}
        self.n_policy, self.n_critic = dims["policy"], dims["critic"]
        plus, minus, src = obs_terms.noise_slots(self.observation_structure["policy"], self.nu)
        self._noise_dst = torch.as_tensor(np.concatenate([plus, minus]), device=dev)
        self._noise_src = torch.as_tensor(np.concatenate([np.arange(len(plus)), src]), device=dev)
        sign = np.concatenate([np.ones(len(plus)), -np.ones(len(src))])
        self._noise_sign = torch.as_tensor(sign, device=dev, dtype=dt)
        noise = self.config.randomisation.noise
        self._noise = (
            None
            if noise is None
            else torch.as_tensor(randomize.noise_scales(noise, self.nu), device=dev, dtype=dt)
        )
        self._ema_alpha = min(1.0, self.dt / self.config.reward.contact_ema_tau)
        self._mass0 = torch.as_tensor(t._mass0, device=dev, dtype=dt)
        self._inertia0 = torch.as_tensor(t._inertia0, device=dev, dtype=dt)
        self._friction0 = torch.as_tensor(t._friction0, device=dev, dtype=dt)
        self._feedforward = self.config.action.feedforward == "plan"
        push = self.config.randomisation.base_push
        self._push_velocity = torch.as_tensor(
            push.velocity if push else (0.0, 0.0), device=dev, dtype=dt
        )
        spawn = t.testbed.spawn
        self._spawn = (spawn.x, spawn.y)
        a, s = ix.contact_adr, self.template.index
        self._contact_slice = slice(a, a + 28)
        self._flag_adr = torch.as_tensor(s.flag_adr, device=dev)

    # -- episodes -----------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> dict[str, torch.Tensor]:
        """Reset every world; returns the observation groups, each (B, n) float32."""
        with _device_scope(self.device, self.sim.torch_stream):
            return self._reset(seed)

    def _reset(self, seed: int | None) -> dict[str, torch.Tensor]:
        if seed is not None:
            self._gen.manual_seed(seed)
        ids = torch.arange(self.num_envs, device=self.device)
        self._reset_worlds(ids, None, None)
        self.obs = self._observe_groups(self._measure(None)[0])
        return self.obs

    def choose_plans(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(plan (n,), base spawn (x, y) (n, 2)) as `G1TrackBase.choose_plan`: with spawn
        randomisation a uniform spawn in X_dom × Y_dom, a uniform sequence and its closest
        plan (ties broken uniformly); else a uniform plan at its own start."""
        g, bank, like = self._gen, self.bank, self.bank.start_xy
        if not self.config.randomisation.spawn:
            plan = torch.randint(len(self.plans), (n,), generator=g, device=self.device)
            return plan, bank.start_xy[plan]
        (x0, x1), (y0, y1) = self._spawn
        xy = torch.stack([_uniform(g, x0, x1, (n,), like), _uniform(g, y0, y1, (n,), like)], dim=1)
        seq = torch.randint(bank.n_sequences, (n,), generator=g, device=self.device)
        dist = torch.linalg.vector_norm(bank.start_xy[None] - xy[:, None], dim=-1)  # (n, P)
        dist = torch.where(bank.sequence[None] == seq[:, None], dist, math.inf)
        best = dist <= dist.amin(dim=1, keepdim=True) + 1e-9
        tie = torch.rand(best.shape, generator=g, device=self.device) * best
        return tie.argmax(dim=1), xy

    def reset_worlds(
        self,
        ids: torch.Tensor,
        plan: torch.Tensor | None = None,
        step: torch.Tensor | None = None,
    ) -> None:
        """Start a new episode in worlds ``ids`` (n,): model randomisation, plan and spawn
        (or the given ``plan`` (n,) at its own start), the start step (RSI, or ``step``
        (n,)), the plan's state there, fresh disturbance schedules."""
        with _device_scope(self.device, self.sim.torch_stream):
            self._reset_worlds(ids.to(self.device), plan, step)

    def _reset_worlds(
        self, ids: torch.Tensor, plan: torch.Tensor | None, step: torch.Tensor | None
    ) -> None:
        n, g, dev, cfg = len(ids), self._gen, self.device, self.config
        if n == 0:
            return
        dr, like = cfg.randomisation, self._mass0
        self.randomise_model(ids)
        chosen, xy = self.choose_plans(n)
        if plan is not None:
            chosen, xy = plan.to(dev), self.bank.start_xy[plan.to(dev)]
        last = torch.clamp(self.bank.n_steps[chosen] - 1 - round(cfg.reset.tail / self.dt), min=0)
        if step is not None:
            k = step.to(dev)
            if bool(((k < 0) | (k >= self.bank.n_steps[chosen])).any()):
                raise ValueError("step must be in [0, n_steps) of each world's plan")
        elif cfg.reset.random_phase:
            k = (torch.rand(n, generator=g, device=dev) * (last + 1).to(like.dtype)).long()
            k = torch.minimum(k, last)
        else:
            k = torch.zeros(n, dtype=torch.long, device=dev)
        self.plan[ids], self.step_index[ids] = chosen, k
        ref = self.bank.fields
        qpos = ref["qpos"][chosen, k].clone()
        qpos[:, 0:2] += xy - self.bank.start_xy[chosen]
        self.sim.reset(ids, qpos, ref["qvel"][chosen, k], ref["qpos"][chosen, k, 7:])
        self.episode_length_buf[ids] = 0
        self._episode_sums[:, ids] = 0.0
        self._action[ids] = 0.0
        force = self.sim.actuator_force[ids].to(self.dtype)
        self._torques[ids] = (force / self.effort)[:, None, :]
        self._hip[ids] = 0.0
        self._pelvis[ids] = 0.0
        if dr.base_push:
            self._next_push[ids] = _uniform(g, *dr.base_push.interval, (n,), like)
        if dr.hand_push:
            self._pulse_start[ids] = _uniform(g, *dr.hand_push.interval, (n, 2), like)
        self._pulse_end[ids] = 0.0
        self._pulse_force[ids] = 0.0

    def randomise_model(self, ids: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-world model randomisation of worlds ``ids`` (Table I friction and
        pseudo-inertia scaling, `G1TrackBase.randomise_model`); returns the draws (n,)."""
        dr, n, like = self.config.randomisation, len(ids), self._mass0
        if dr.friction:
            mu = _uniform(self._gen, *dr.friction, (n,), like)
        else:
            mu = torch.full((n,), math.nan, device=self.device, dtype=self.dtype)
        alpha = (
            _uniform(self._gen, *dr.mass_scale, (n,), like)
            if dr.mass_scale
            else torch.ones(n, device=self.device, dtype=self.dtype)
        )
        k = len(self._friction0)
        friction = mu[:, None].expand(n, k) if dr.friction else self._friction0[None].expand(n, k)
        self.sim.set_model(
            ids,
            friction,
            self.index.env_geoms,
            alpha[:, None] * self._mass0[None],
            alpha[:, None, None] * self._inertia0[None],
            self.index.mass_bodies,
        )
        return {"friction": mu, "mass_scale": alpha}

    # -- stepping -------------------------------------------------------------------------------
    def validate_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """``actions`` (B, nu) on the env's device and dtype, clipped to [-1, 1]. Raises
        ValueError for a wrong shape, or naming the (world, joint) indices of non-finite
        entries."""
        a = torch.as_tensor(actions, device=self.device).detach().to(self.dtype)
        if a.shape != (self.num_envs, self.nu):
            raise ValueError(
                f"actions have shape {tuple(a.shape)}, expected {(self.num_envs, self.nu)}"
            )
        bad = ~torch.isfinite(a)
        if bool(bad.any()):
            where = torch.nonzero(bad).tolist()
            worlds = sorted({w for w, _ in where})
            raise ValueError(
                f"actions have non-finite entries in worlds {worlds} at (world, joint) {where[:20]}"
            )
        return a.clamp(-1.0, 1.0)

    def _disturb(self) -> None:
        """Table I pushes due at each world's time (`G1TrackBase.disturb`; the pulse
        schedule and wrench of `randomize`)."""
        dr, sim, g, t = self.config.randomisation, self.sim, self._gen, self.sim.time
        t = t.to(self.dtype)
        if dr.base_push:
            due = t >= self._next_push
            if bool(due.any()):
                dv = _uniform(g, -1.0, 1.0, (self.num_envs, 2), t) * self._push_velocity
                sim.qvel[:, 0:2] += (dv * due[:, None]).to(sim.qvel.dtype)
                nxt = t + _uniform(g, *dr.base_push.interval, (self.num_envs,), t)
                self._next_push.copy_(torch.where(due, nxt, self._next_push))
        if not dr.hand_push:
            return
        hp, B = dr.hand_push, self.num_envs
        # drawn for every world each step (no device synchronisation to ask which begin)
        direction = torch.randn(B, 2, 3, generator=g, device=self.device, dtype=self.dtype)
        new = (
            randomize.hand_push_force(direction, _uniform(g, *hp.force, (B, 2), t)),
            _uniform(g, *hp.duration, (B, 2), t),
            _uniform(g, *hp.interval, (B, 2), t),
        )
        begin = t[:, None] >= self._pulse_start  # (B, 2)
        start, end, force, on = randomize.pulse_schedule(
            t[:, None], self._pulse_start, self._pulse_end, self._pulse_force, begin, new
        )
        self._pulse_start.copy_(start)
        self._pulse_end.copy_(end)
        self._pulse_force.copy_(force)
        wrench = randomize.palm_wrench(
            force * on[..., None],
            sim.site_xpos[:, self.hand_sites].to(self.dtype),
            sim.xipos[:, self.hand_bodies].to(self.dtype),
        )
        sim.xfrc_applied[:, self.hand_bodies] = wrench.to(sim.xfrc_applied.dtype)

    def _measure(self, ids: torch.Tensor | None) -> tuple[torch.Tensor, dict[str, Any]]:
        """The clean critic vector (n, n_critic) and the reward quantities of worlds
        ``ids`` (None: all), by the single env's `observations.observe`."""
        sim, ix, dt = self.sim, self.index, self.dtype
        sel = slice(None) if ids is None else ids
        ref = self.bank.at(self.plan[sel], self.step_index[sel], _MEASURED)
        critic, m = obs_terms.observe(
            p=sim.qpos[sel, 0:3].to(dt),
            R=sim.rotation(ix.root)[sel].to(dt),
            qvel=sim.qvel[sel].to(dt),
            q=sim.qpos[sel, 7:].to(dt),
            com=sim.subtree_com[sel, ix.root].to(dt),
            frames=sim.site_xpos[sel][:, self.frame_sites].to(dt),
            contacts=sim.sensordata[sel, self._contact_slice].to(dt).reshape(-1, 4, 7),
            ref=ref,
            action=self._action[sel],
            torques=self._torques[sel],
            obstacle=self.obstacle,
            weight=ix.weight,
        )
        m["ref"] = ref
        return critic, m

    def observe(self) -> dict[str, torch.Tensor]:
        """The observation groups of every world at its current state (fresh noise), as
        `step` returns them: name -> (B, n) float32."""
        with _device_scope(self.device, self.sim.torch_stream):
            return self._observe_groups(self._measure(None)[0])

    def _observe_groups(self, critic: torch.Tensor) -> dict[str, torch.Tensor]:
        """Policy (noisy) and critic groups, clipped to the bound, float32."""
        bound = self.config.observation.bound
        policy = critic[:, : self.n_policy].clone()
        if self._noise is not None:
            u = (
                _uniform(self._gen, -1.0, 1.0, (len(policy), len(self._noise)), policy)
                * self._noise
            )
            policy[:, self._noise_dst] += u[:, self._noise_src] * self._noise_sign
        return {
            "policy": policy.clamp(-bound, bound).float(),
            "critic": critic.clamp(-bound, bound).float(),
        }

    def step(
        self, actions: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """One policy step of every world: ``(obs, reward (B,), terminated (B,),
        truncated (B,), extras)``. ``extras``: ``terms`` (reward term -> (B,)),
        ``root_fall``, ``excessive_tilt``, ``sim_unstable`` (B,) bool, ``final_obs`` (the
        pre-reset observation groups), ``log`` (scalars: per-episode means of every
        reward term and episode ends over the episodes that ended in this step, and the
        count of unstable worlds)."""
        with _device_scope(self.device, self.sim.torch_stream):
            return self._step(actions)

    def _step(
        self, actions: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        a = self.validate_actions(actions)
        sim, tc = self.sim, self.config.termination
        ar = torch.arange(self.num_envs, device=self.device)
        ref_q = self.bank.fields["qpos"]
        sim.ctrl[:] = joint_targets(
            ref_q[self.plan, self.step_index + 1, 7:], self.action_scale, a
        ).to(sim.ctrl.dtype)
        ff = 0.0
        if self._feedforward:
            ff = feedforward_torque(
                self.bank.fields["tau"][self.plan, self.step_index], self.effort
            )
            sim.qfrc_applied[:, self.act_dofs] = ff.to(sim.qfrc_applied.dtype)
        self._disturb()
        unstable = sim.step(self.config.sim.decimation)
        self.step_index += 1
        self.episode_length_buf += 1
        self._torques.copy_(torch.roll(self._torques, 1, dims=1))
        self._torques[:, 0] = (sim.actuator_force.to(self.dtype) + ff) / self.effort
        prev = self._action.clone()
        self._action.copy_(a)
        flags = sim.sensordata[:, self._flag_adr].to(self.dtype)
        critic, m = self._measure(None)
        ref = m["ref"]
        fall = terminations.root_fall(
            sim.qpos[:, 2].to(self.dtype), ref["qpos"][:, 2], tc.max_base_drop
        )
        tilt = terminations.excessive_tilt(m["R"], ref["rot"], tc.max_tilt)
        torso = terminations.torso_contact(
            sim.sensordata[:, self.index.torso_adr], tc.torso_contact
        )
        fall, tilt, torso = fall & ~unstable, tilt & ~unstable, torso & ~unstable
        terminated = unstable | fall | tilt | torso
        exhausted = terminations.guide_exhausted(self.step_index, self.bank.n_steps[self.plan])
        time_out = self.episode_length_buf >= self.max_episode_length
        truncated = ~terminated & (exhausted | time_out)
        hip = ((flags[:, 0] > 0) | (flags[:, 1] > 0)).to(self.dtype)
        self._hip.copy_(rewards.contact_ema(self._hip, hip, self._ema_alpha))
        pelvis = (flags[:, 2] > 0).to(self.dtype)
        self._pelvis.copy_(rewards.contact_ema(self._pelvis, pelvis, self._ema_alpha))
        terms = rewards.reward_terms(
            self.config.reward,
            q_err=m["q_err"],
            com_err=m["com_err"],
            ee_err=m["ee_err"],
            force=m["force"],
            ref_force=ref["force"],
            normal=ref["normal"],
            active=ref["active"],
            has_forces=self.bank.has_forces[self.plan],
            hip_ema=self._hip,
            pelvis_ema=self._pelvis,
            action=a,
            previous_action=prev,
            alive=(~terminated).to(self.dtype),
            weight=self.index.weight,
        )
        names = [f"reward_{n}" for n in REWARD_TERMS]
        stacked = torch.stack([terms[n] for n in names])  # (n_terms, B)
        if bool(unstable.any()):
            # an unstable world has no meaningful state: it earns nothing this step, and
            # its observation is replaced by the reset below
            stacked = torch.where(unstable, 0.0, stacked)
            critic = torch.where(unstable[:, None], 0.0, critic)
        terms = dict(zip(names, stacked, strict=True))
        reward = stacked.sum(0)
        self._episode_sums += stacked
        obs = self._observe_groups(critic)
        done = terminated | truncated
        log = self._log(done, {"root_fall": fall, "excessive_tilt": tilt, "torso_contact": torso,
                               "sim_unstable": unstable, "time_out": truncated})  # fmt: skip
        extras: dict[str, Any] = {
            "terms": terms,
            "root_fall": fall,
            "excessive_tilt": tilt,
            "torso_contact": torso,
            "sim_unstable": unstable,
            "time_outs": truncated,
            "log": log,
        }
        ids = ar[done]
        if len(ids):
            extras["final_obs"] = {g: v.clone() for g, v in obs.items()}
            self._reset_worlds(ids, None, None)
            fresh = self._observe_groups(self._measure(ids)[0])
            for g in obs:
                obs[g][ids] = fresh[g]
        self.obs = obs
        return obs, reward.float(), terminated, truncated, extras

    def _log(
        self, done: torch.Tensor, ends: dict[str, torch.Tensor]
    ) -> dict[str, float | torch.Tensor]:
        n_unstable = int(ends["sim_unstable"].sum())
        self.unstable_count += n_unstable
        log: dict[str, float | torch.Tensor] = {
            "/sim/unstable_worlds": float(n_unstable),
            "/sim/unstable_total": float(self.unstable_count),
        }
        n = int(done.sum())
        if n == 0:
            return log
        means = self._episode_sums[:, done].mean(1)
        for name, mean in zip(REWARD_TERMS, means, strict=True):
            log[f"/episode_reward/{name}"] = mean
        log["/episode/length"] = self.episode_length_buf[done].to(self.dtype).mean()
        for name, flag in ends.items():
            log[f"/termination/{name}"] = (flag & done).sum().to(self.dtype) / n
        return log

    def close(self) -> None:
        self.template.close()
