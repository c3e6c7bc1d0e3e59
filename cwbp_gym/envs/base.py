"""`G1TrackBase`: scene, dataset, references, physics stepping and domain randomisation of
the G1 tracking envs (Playground's base layer); the task lives in `g1_confined_track`."""

from __future__ import annotations

import copy
import dataclasses
import math
import os
from collections import OrderedDict
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from cwbp_gym.dataset import Dataset, Plan
from cwbp_gym.envs import randomize
from cwbp_gym.envs.config import TrackConfig, make_config
from cwbp_gym.envs.dataset_source import env_dataset
from cwbp_gym.envs.reference import Reference, build_reference
from cwbp_gym.envs.scene import SceneIndex, build_scene, index_scene
from cwbp_gym.registry import load_testbed

__all__ = ["WARNING_NAMES", "G1TrackBase"]

#: MuJoCo warnings whose counters mark an unstable step (all of mjtWarning).
WARNING_NAMES: tuple[str, ...] = tuple(
    mujoco.mjtWarning(i).name for i in range(mujoco.mjtWarning.mjNWARNING.value)
)
_CACHE = 8  # references kept per env (each ~1-2 MB for a 15 s plan)


class G1TrackBase(gym.Env):
    """Loads the testbed scene and the dataset, resamples plans, steps the physics."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(
        self,
        testbed: str,
        *,
        dataset: str | os.PathLike[str] | Dataset | None = None,
        sequence: str | None = None,
        config: TrackConfig | dict | None = None,
        dr: bool = True,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
    ) -> None:
        self.config = cfg = make_config(config, dr=dr)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r} not in {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.testbed = load_testbed(testbed)
        self.dataset = env_dataset(dataset, testbed, sequence, cfg.sim.locked)
        self.plans: tuple[Plan, ...] = self.dataset.plans
        self.model = build_scene(
            self.testbed, timestep=cfg.sim.timestep, locked=cfg.sim.locked, gains=cfg.sim.gains
        )
        self.data = mujoco.MjData(self.model)
        self.index: SceneIndex = index_scene(self.model, self.testbed, cfg.randomisation.mass_links)
        self._nominal = copy.deepcopy(self.model)  # FK for references; DR never touches it
        self.dt = cfg.sim.control_dt
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self.nu = self.model.nu
        scale = cfg.action.scale
        self.action_scale = np.broadcast_to(np.asarray(scale, dtype=float), (self.nu,)).copy()
        self._mass0 = self.model.body_mass[self.index.mass_bodies].copy()
        self._inertia0 = self.model.body_inertia[self.index.mass_bodies].copy()
        self._friction0 = self.model.geom_friction[self.index.env_geoms, 0].copy()
        self._by_sequence = {
            s: np.array([i for i, p in enumerate(self.plans) if p.sequence == s])
            for s in sorted({p.sequence for p in self.plans})
        }
        self._starts = np.stack([p.initial_base_xy for p in self.plans])
        self._refs: OrderedDict[int, Reference] = OrderedDict()
        self._renderer: Any = None
        self._width, self._height = width, height
        self._warnings = self.data.warning.number  # live view of the counters

    @property
    def max_episode_steps(self) -> int:
        """Policy steps of the longest plan (an episode from step 0 of it)."""
        return max(int(np.floor(p.duration / self.dt + 1e-9)) for p in self.plans)

    # -- references ---------------------------------------------------------------------
    def reference(self, plan: int) -> Reference:
        """The resampled reference of ``self.plans[plan]`` (cached)."""
        if plan in self._refs:
            self._refs.move_to_end(plan)
            return self._refs[plan]
        obs = self.config.observation
        ref = build_reference(
            self.plans[plan],
            self._nominal,
            dt=self.dt,
            root=self.index.root,
            ee_sites=self.index.ee_sites,
            lookahead_steps=obs.lookahead_steps,
            weight=self.index.weight,
            end_effectors=self.dataset.meta.layout.end_effectors,
        )
        self._refs[plan] = ref
        if len(self._refs) > _CACHE:
            self._refs.popitem(last=False)
        return ref

    def choose_plan(self, rng: np.random.Generator) -> tuple[int, np.ndarray]:
        """(plan index, base spawn (x, y)): with spawn randomisation a uniform spawn in
        X_dom × Y_dom of a uniformly drawn sequence and its closest plan; else a uniform plan
        at its own start."""
        if self.config.randomisation.spawn:
            xy = randomize.sample_spawn(rng, self.testbed.spawn)
            pool = self._by_sequence[list(self._by_sequence)[rng.integers(len(self._by_sequence))]]
            return int(pool[randomize.closest_plan_index(rng, self._starts[pool], xy)]), xy
        i = int(rng.integers(len(self.plans)))
        return i, self.plans[i].initial_base_xy.copy()

    # -- domain randomisation -------------------------------------------------------------
    def randomise_model(self, rng: np.random.Generator) -> dict[str, float]:
        """Per-episode model randomisation (friction, pseudo-inertia); returns the draws."""
        dr, m, ix = self.config.randomisation, self.model, self.index
        mu = randomize.sample_uniform(rng, dr.friction) if dr.friction else None
        m.geom_friction[ix.env_geoms, 0] = self._friction0 if mu is None else mu
        alpha = randomize.sample_uniform(rng, dr.mass_scale) if dr.mass_scale else 1.0
        randomize.scale_mass_inertia(m, ix.mass_bodies, self._mass0, self._inertia0, alpha)
        mujoco.mj_setConst(m, self.data)
        return {"friction": float("nan") if mu is None else mu, "mass_scale": alpha}

    def reset_disturbances(self, rng: np.random.Generator) -> None:
        """Schedule the first base push and hand push pulses of an episode."""
        dr = self.config.randomisation
        self._next_push = (
            randomize.sample_uniform(rng, dr.base_push.interval) if dr.base_push else math.inf
        )
        gap = dr.hand_push.interval if dr.hand_push else None
        self._pulse_start = np.array(
            [randomize.sample_uniform(rng, gap) if gap else math.inf for _ in range(2)]
        )
        self._pulse_end = np.zeros(2)
        self._pulse_force = np.zeros((2, 3))

    def disturb(self, rng: np.random.Generator) -> None:
        """Table I pushes due at the current time: a base (x, y) velocity change, and palm
        force pulses (`randomize.pulse_schedule`) applied as a wrench at the palm link's
        CoM (force and its moment)."""
        dr, d, t = self.config.randomisation, self.data, self.data.time
        if t >= self._next_push:
            d.qvel[0:2] += randomize.sample_push_velocity(rng, dr.base_push.velocity)
            self._next_push = t + randomize.sample_uniform(rng, dr.base_push.interval)
        if not dr.hand_push:
            return
        begin = t >= np.asarray(self._pulse_start)
        if not begin.any() and not (np.asarray(self._pulse_end) > 0.0).any():
            return  # no pulse acts, none begins, the last one's wrench was cleared
        new = np.zeros((2, 3)), np.zeros(2), np.zeros(2)
        for h in np.flatnonzero(begin):  # draws only for the pulses that begin
            new[0][h], new[1][h] = randomize.sample_hand_push(rng, dr.hand_push)
            new[2][h] = randomize.sample_uniform(rng, dr.hand_push.interval)
        self._pulse_start, self._pulse_end, self._pulse_force, on = randomize.pulse_schedule(
            t, self._pulse_start, self._pulse_end, self._pulse_force, begin, new
        )
        ix = self.index
        d.xfrc_applied[ix.hand_bodies] = randomize.palm_wrench(
            self._pulse_force * on[:, None], d.site_xpos[ix.hand_sites], d.xipos[ix.hand_bodies]
        )

    # -- physics --------------------------------------------------------------------------
    def place(self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Reset the simulation to ``qpos``, ``qvel`` with actuator targets ``ctrl``."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        self.data.ctrl[:] = ctrl
        mujoco.mj_forward(self.model, self.data)

    def simulate(self) -> bool:
        """Run ``decimation`` physics steps, checking MuJoCo's warning counters after each;
        stops at the first warning. Returns True when the simulation went unstable."""
        m, d, counts = self.model, self.data, memoryview(self._warnings)
        for _ in range(self.config.sim.decimation):
            mujoco.mj_step(m, d)
            if any(counts):
                return True
        mujoco.mj_kinematics(m, d)  # positions, CoM at the new state (sensors keep the
        mujoco.mj_comPos(m, d)  # contact forces of the last step)
        return False

    def warnings(self) -> list[str]:
        """Names of the MuJoCo warnings raised since the last reset."""
        return [n for n, c in zip(WARNING_NAMES, self._warnings, strict=True) if c > 0]

    # -- rendering and pickling -----------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode")
            return None
        if self._renderer is None:
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

            self._renderer = MujocoRenderer(
                self.model, self.data, width=self._width, height=self._height, camera_name="track"
            )
        return self._renderer.render(self.render_mode)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        del state["_warnings"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._warnings = self.data.warning.number

    def __deepcopy__(self, memo: dict[int, Any]) -> G1TrackBase:
        new = self.__class__.__new__(self.__class__)
        memo[id(self)] = new
        new.__setstate__(copy.deepcopy(self.__getstate__(), memo))
        return new

    @property
    def spec(self) -> gym.envs.registration.EnvSpec | None:
        return self._spec

    @spec.setter
    def spec(self, value: gym.envs.registration.EnvSpec | None) -> None:
        # The registry cannot know the plan length: fill max_episode_steps in from the plans.
        if value is not None and value.max_episode_steps is None and hasattr(self, "plans"):
            value = dataclasses.replace(value, max_episode_steps=self.max_episode_steps)
        self._spec = value

    _spec: gym.envs.registration.EnvSpec | None = None
