"""The `G1ConfinedTrack-*` task: residual tracking of whole-body reference plans."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from cwbp_gym.envs import observations as obs_terms
from cwbp_gym.envs import randomize, rewards, terminations
from cwbp_gym.envs.actions import feedforward_torque, joint_targets, validate_action
from cwbp_gym.envs.base import G1TrackBase

__all__ = ["G1ConfinedTrackEnv"]


class G1ConfinedTrackEnv(G1TrackBase):
    """
    ## Description
    The Unitree G1 (27 DoF) tracks a whole-body reference plan through a confined-space
    testbed (the paper's `Hole`, `ObstructedHole`, `TiltedStairs`, or any testbed of the
    registry) with a residual policy on top of the plan's joint trajectory: the training
    environment of Gonzalez & Sentis §IV-E. Plans come
    from a `cwbp_gym.dataset` file (default: the shipped ``DEFAULT_DATASET``); the scene is the
    testbed of `cwbp_gym.registry` built by `cwbp_gym.scenes` around the MuJoCo G1 of
    `cwbp_gym.robot`. Physics runs at 200 Hz, the policy at 50 Hz (`SimConfig`).

    ## Action Space
    `Box(-1, 1, (27,), float32)`: a residual on the joint targets,
    ``q_target = q_ref(t + dt) + scale * clip(a, -1, 1)`` (``scale`` [rad] per joint in
    `ActionConfig`, default ``0.25 · effort / kp``), tracked by MuJoCo position actuators
    with the G1's motor-derived PD gains under the URDF torque limits. Joints are
    `cwbp_gym.robot.actuated_joints()` in order. A wrong shape or a NaN/inf entry raises
    `ValueError` naming the offending indices; finite entries outside [-1, 1] are clipped.
    With ``config={"action": {"feedforward": "plan"}}`` the plan's joint torques (clipped
    to the effort limits) are added to the PD torque (default "none", the paper's).

    ## Observation Space
    `Dict(policy=Box, critic=Box)`, float32, every entry clipped to ±1000. The slices are in
    ``env.observation_structure[group][term]`` (units and meaning in
    ``env.observation_terms``). *policy* (454 entries by default): base position (3),
    orientation (6D, 6) and velocity (6) errors, CoM error (3), joint position and velocity
    errors (27 + 27), base-relative hand, knee and foot errors (18), noisy base velocities
    (3 + 3), projected gravity (3), joint positions and velocities (27 + 27), the previous
    residual (27), the torque history (3 × 27), obstacle distances of the 7 planning frames
    (7), plan and phase progress (2), and at 4 look-ahead offsets (0, 0.2, 0.5, 1 s) the
    planned contact flags, forces and surface normals (4 × 28) and hand, knee and foot
    references (4 × 18). *critic* (482): the same terms without noise, then the measured
    contact forces (12), contact locations (12) and contact flags (4) of feet and palms.

    ## Rewards
    Table II, each weighted term in ``info["reward_<name>"]``, the reward their sum:
    ``joint_pos`` 1.0·exp(-mean Δq²/0.3²), ``com_pos`` 1.5·exp(-|Δc|²/0.05²), ``ee_pos``
    2.0·exp(-mean |Δp_ee|²/0.05²) (base-relative), ``foot_force`` / ``hand_force``
    1.0·exp(-mean |Δf|²/σ²) with σ = 60 / 20 N, ``friction_cone`` -0.5·Σ(max(0, |f_t| -
    μ f_n)/(m g))², ``hip_contact`` / ``pelvis_contact`` -1.0 / -3.0 · EMA(contact) (τ =
    0.5 s), ``action`` -0.05·|a|², ``action_rate`` -0.5·|a - a_prev|², ``alive`` 0.5.

    ## Starting State
    Reference state initialisation (DeepMimic): a plan step drawn uniformly in
    [0, N - 1 s], the robot placed at the plan's state there (configuration and velocity).
    With spawn randomisation the base (x, y) is drawn in the testbed's X_dom × Y_dom and
    the closest plan of a random sequence becomes the reference (the robot keeps its
    offset from it). ``reset(options={"plan": i, "step": k})`` fixes the plan (index into
    ``env.plans`` or job id) and the start step.

    ## Episode End
    Terminated: root falling (base 0.25 m below its reference), excessive tilt (base z
    axis 0.8 rad from the reference's), torso contact with the testbed (a robot toppled
    onto the stairs leans on them, its base neither low nor tilted enough;
    ``info["torso_contact"]``), or simulation instability (any MuJoCo warning counter
    after any physics substep: ``info["sim_unstable"]``; the episode ends, nothing is
    reset silently). Truncated: guide exhaustion, the last step of the plan
    (``env.spec.max_episode_steps`` is the longest plan's length).

    ## Arguments
    ``gymnasium.make(id, dataset=None, sequence=None, config=None, dr=True,
    render_mode=None, width=640, height=480)``, with ``id`` ``G1ConfinedTrack-<Testbed>-v0``
    for any testbed of the registry (``$CWBP_REGISTRY`` included), or
    ``G1ConfinedTrack-v0`` and ``testbed=NAME``: ``dataset`` a path, registry name or
    `Dataset` (None: ``DEFAULT_DATASET``); ``sequence`` restricts the plans to one contact
    sequence; ``config`` a `TrackConfig` or nested overrides
    (``{"reward": {"ee_weight": 3.0}}``); ``dr=False`` turns off all of Table I
    (observation noise, pseudo-inertia scaling, friction, base and hand pushes, spawn);
    ``render_mode`` "rgb_array" or "human" (tracking camera "track").

    The same task for many worlds at once (`cwbp_gym.vec`: `mujoco.batch` on the CPU
    cores, MuJoCo Warp on a GPU): ``gymnasium.make_vec(id, num_envs=N,
    vectorization_mode="vector_entry_point", device="cpu" | "cuda:0", ...)``, or rsl-rl's
    `VecEnv` `cwbp_gym.wrappers.rsl_rl.RslRlBatchedVecEnv`.

    ## Version History
    * v0: initial release (paper §IV-E, Tables I and II).
    """

    def __init__(self, testbed: str | None = None, **kwargs: Any) -> None:
        if testbed is None:  # G1ConfinedTrack-v0 takes the testbed as an argument
            from cwbp_gym.registry import list_testbeds

            raise ValueError(f"give testbed=NAME; valid: {list_testbeds()}")
        super().__init__(testbed, **kwargs)
        cfg = self.config.observation
        self.observation_terms = {
            "policy": obs_terms.policy_terms(self.nu, cfg),
            "critic": obs_terms.critic_terms(self.nu, cfg),
        }
        self.observation_structure = {
            g: obs_terms.layout(t) for g, t in self.observation_terms.items()
        }
        dims = {g: sum(t.size for t in terms) for g, terms in self.observation_terms.items()}
        self.observation_space = spaces.Dict(
            {g: spaces.Box(-cfg.bound, cfg.bound, (n,), np.float32) for g, n in dims.items()}
        )
        self.action_space = spaces.Box(-1.0, 1.0, (self.nu,), np.float32)
        self._n_policy, self._n_critic, self._bound = dims["policy"], dims["critic"], cfg.bound
        self._buf = np.empty(dims["critic"] + dims["policy"])  # [critic | policy] float64
        plus, minus, src = obs_terms.noise_slots(self.observation_structure["policy"], self.nu)
        self._noise_dst = dims["critic"] + np.concatenate([plus, minus])
        self._noise_src = np.concatenate([np.arange(len(plus)), src])
        self._noise_sign = np.concatenate([np.ones(len(plus)), -np.ones(len(src))])
        noise = self.config.randomisation.noise
        self._noise = None if noise is None else randomize.noise_scales(noise, self.nu)
        self._noise_rows = np.zeros((0, len(self._noise_dst)))
        self._noise_next = 0
        self._ema_alpha = min(1.0, self.dt / self.config.reward.contact_ema_tau)
        self._range = cfg.obstacle_range
        self._feedforward = self.config.action.feedforward == "plan"
        self._plan, self._ref, self._k = 0, self.reference(0), 0

    # -- episode --------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        rng, options = self.np_random, options or {}
        draws = self.randomise_model(rng)
        plan, xy = self.choose_plan(rng)
        if "plan" in options:
            key = options["plan"]
            plan = self.plans.index(self.dataset[key]) if isinstance(key, str) else int(key)
            xy = self.plans[plan].initial_base_xy.copy()
        self._plan, self._ref = plan, (ref := self.reference(plan))
        last = max(0, ref.n_steps - 1 - round(self.config.reset.tail / self.dt))
        k0 = int(rng.integers(last + 1)) if self.config.reset.random_phase else 0
        self._k = int(options.get("step", k0))
        if not 0 <= self._k < ref.n_steps:
            raise ValueError(f"options['step'] must be in [0, {ref.n_steps}), got {self._k}")
        qpos = ref.qpos[self._k].copy()
        qpos[0:2] += xy - self.plans[plan].initial_base_xy
        self.place(qpos, ref.qvel[self._k], ref.qpos[self._k, 7:])
        self._action = np.zeros(self.nu)
        self._torques = np.tile(
            self.data.actuator_force / self.index.effort,
            (self.config.observation.torque_history, 1),
        )
        self._hip = self._pelvis = 0.0
        self.reset_disturbances(rng)
        self._noise_next = len(self._noise_rows)  # draw afresh from the reseeded generator
        obs, _ = self._observe()
        return obs, {**self._info(False), "spawn_xy": xy, **draws}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        a = validate_action(action, self.nu)
        ref, d, tc = self._ref, self.data, self.config.termination
        d.ctrl[:] = joint_targets(ref.qpos[self._k + 1, 7:], self.action_scale, a)
        ff = 0.0
        if self._feedforward:
            ff = feedforward_torque(ref.tau[self._k], self.index.effort)
            d.qfrc_applied[self.index.act_dofs] = ff
        self.disturb(self.np_random)
        unstable = self.simulate()
        self._k = k = self._k + 1
        self._torques[1:] = self._torques[:-1]
        np.divide(d.actuator_force + ff, self.index.effort, out=self._torques[0])
        prev, self._action = self._action, a
        obs, m = self._observe()
        fall = bool(terminations.root_fall(d.qpos[2], ref.qpos[k, 2], tc.max_base_drop))
        tilt = bool(terminations.excessive_tilt(m["R"], ref.rot[k], tc.max_tilt))
        torso = bool(
            terminations.torso_contact(d.sensordata[self.index.torso_adr], tc.torso_contact)
        )
        terminated = bool(unstable or fall or tilt or torso)
        truncated = bool(not terminated and terminations.guide_exhausted(k, ref.n_steps))
        hip_l, hip_r, pelvis = d.sensordata[self.index.flag_adr].tolist()
        self._hip = rewards.contact_ema(self._hip, float(hip_l > 0 or hip_r > 0), self._ema_alpha)
        self._pelvis = rewards.contact_ema(self._pelvis, float(pelvis > 0), self._ema_alpha)
        terms = self._reward_terms(m, a, prev, alive=not terminated)
        info = self._info(unstable)
        info["root_fall"], info["excessive_tilt"], info["torso_contact"] = fall, tilt, torso
        info.update(terms)
        if self.render_mode == "human":
            self.render()
        return obs, float(sum(terms.values())), terminated, truncated, info

    # -- terms ----------------------------------------------------------------------------
    def _observe(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Both observation groups, and the clean quantities the reward reuses."""
        d, ix, ref, k = self.data, self.index, self._ref, self._k
        critic, m = obs_terms.observe(
            p=d.qpos[0:3],
            R=d.xmat[ix.root].reshape(3, 3),
            qvel=d.qvel,
            q=d.qpos[7:],
            com=d.subtree_com[ix.root],
            frames=d.site_xpos[ix.frame_sites],
            contacts=d.sensordata[ix.contact_adr : ix.contact_adr + 28].reshape(4, 7),
            ref={n: getattr(ref, n)[k] for n in obs_terms.REFERENCE_KEYS},
            action=self._action,
            torques=self._torques,
            obstacle=(ix.obstacle_A, ix.obstacle_b, ix.n_faces, self._range),
            weight=ix.weight,
        )
        buf = self._buf
        buf[: self._n_critic] = critic
        buf[self._n_critic :] = critic[: self._n_policy]
        if self._noise is not None:
            buf[self._noise_dst] += self._noise_row()
        np.minimum(np.maximum(buf, -self._bound, out=buf), self._bound, out=buf)
        out = buf.astype(np.float32)
        return {"policy": out[self._n_critic :], "critic": out[: self._n_critic]}, m

    def _noise_row(self) -> np.ndarray:
        """Signed Table I noise for the policy slots of one step (drawn 64 steps at a time)."""
        if self._noise_next >= len(self._noise_rows):
            u = self.np_random.uniform(-1.0, 1.0, (64, len(self._noise))) * self._noise
            self._noise_rows = u[:, self._noise_src] * self._noise_sign
            self._noise_next = 0
        self._noise_next += 1
        return self._noise_rows[self._noise_next - 1]

    def _reward_terms(
        self, m: dict[str, Any], a: np.ndarray, prev: np.ndarray, *, alive: bool
    ) -> dict[str, float]:
        ref, k = self._ref, self._k
        terms = rewards.reward_terms(
            self.config.reward,
            q_err=m["q_err"],
            com_err=m["com_err"],
            ee_err=m["ee_err"],
            force=m["force"],
            ref_force=ref.force[k],
            normal=ref.normal[k],
            active=ref.active[k],
            has_forces=self.plans[self._plan].contact_forces is not None,
            hip_ema=self._hip,
            pelvis_ema=self._pelvis,
            action=a,
            previous_action=prev,
            alive=float(alive),
            weight=self.index.weight,
        )
        return {n: float(v) for n, v in terms.items()}

    def _info(self, unstable: bool) -> dict[str, Any]:
        return {
            "plan": self.plans[self._plan].job_id,
            "plan_index": self._plan,
            "phase": int(self._ref.phase[self._k]),
            "step": self._k,
            "time": self._k * self.dt,
            "sim_unstable": unstable,
            "sim_warnings": ",".join(self.warnings()) if unstable else "",
        }
