"""The one configuration of the `G1ConfinedTrack-*` environments: frozen, keyword-only
dataclasses with units, built by `make_config` (mjlab's factory style, no subclass variants).

Sources: the paper's §IV-E, Table I (``tab:dr-terms``: noise and domain randomisation) and
Table II (``tab:residual-rewards``: reward kernels, σ and weights). Values the paper leaves
open are marked "ours" with the reason.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from cwbp_gym.robot import g1

__all__ = [
    "FEEDFORWARD",
    "MASS_LINKS",
    "ActionConfig",
    "BasePushConfig",
    "HandPushConfig",
    "NoiseConfig",
    "ObservationConfig",
    "RandomisationConfig",
    "ResetConfig",
    "RewardConfig",
    "SimConfig",
    "TerminationConfig",
    "TrackConfig",
    "default_action_scale",
    "make_config",
]


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Physics: 200 Hz MuJoCo steps, a policy step every ``decimation`` of them (50 Hz)."""

    timestep: float = 0.005  # [s] physics step (200 Hz)
    decimation: int = 4  # physics steps per policy step -> 0.02 s, 50 Hz
    locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS  # the paper's 27-DoF model
    gains: str = "tracking"  # PD profile of cwbp_gym.robot.g1.GAIN_PROFILES

    @property
    def control_dt(self) -> float:
        """[s] policy step."""
        return self.timestep * self.decimation


def default_action_scale(
    locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS, gains: str = "tracking"
) -> tuple[float, ...]:
    """Per-joint residual scale [rad]: ``0.25 · effort / kp`` (mjlab / BeyondMimic G1 rule:
    a full residual asks a quarter of the joint's torque limit from its PD)."""
    specs = [g1.joint_specs()[j] for j in g1.actuated_joints(locked)]
    return tuple(0.25 * s.effort / s.gains(gains)[0] for s in specs)


#: ``ActionConfig.feedforward`` values: no feed-forward (the paper), or the plan's torques.
FEEDFORWARD: tuple[str, ...] = ("none", "plan")


@dataclass(frozen=True, kw_only=True)
class ActionConfig:
    """``q_target = q_ref(t + dt) + scale * clip(a, -1, 1)``; a float ``scale`` applies to
    every joint. ``feedforward="plan"`` adds the plan's joint torques at the current step
    (held on the knot interval) to the PD torque, each clipped to the joint's effort limit;
    the default "none" is the paper's PD-only residual."""

    scale: tuple[float, ...] | float = field(default_factory=default_action_scale)  # [rad]
    feedforward: str = "none"


@dataclass(frozen=True, kw_only=True)
class ObservationConfig:
    """Look-ahead, history and ranges of the policy and critic observations."""

    lookahead_steps: tuple[int, ...] = (0, 10, 25, 50)  # policy steps ahead (0-1 s), ours
    torque_history: int = 3  # past policy steps of applied joint torque, ours
    obstacle_range: float = 1.0  # [m] obstacle distances are clipped to [-range, range]
    bound: float = 1000.0  # every observation entry is clipped to [-bound, bound]


@dataclass(frozen=True, kw_only=True)
class NoiseConfig:
    """Additive uniform observation noise U(-a, a) on proprioception (Table I)."""

    base_lin_vel: float = 0.15  # [m/s]
    base_ang_vel: float = 0.15  # [rad/s]
    projected_gravity: float = 0.05  # [-]
    joint_pos: float = 0.1  # [rad]
    joint_vel: float = 0.1  # [rad/s]


@dataclass(frozen=True, kw_only=True)
class BasePushConfig:
    """Base push: add U(-v, v) to the base (x, y) velocity (Table I: ±0.1, ±0.4 m/s) at
    intervals drawn from ``interval`` (ours, mjlab's push_robot default)."""

    velocity: tuple[float, float] = (0.1, 0.4)  # [m/s] half-ranges in world x, y
    interval: tuple[float, float] = (1.0, 3.0)  # [s]


@dataclass(frozen=True, kw_only=True)
class HandPushConfig:
    """Hand push: a force of magnitude U(15, 30) N in a uniformly random direction on one
    palm for U(0.2, 0.5) s (Table I), pulses ``interval`` apart per hand (ours)."""

    force: tuple[float, float] = (15.0, 30.0)  # [N]
    duration: tuple[float, float] = (0.2, 0.5)  # [s]
    interval: tuple[float, float] = (1.0, 3.0)  # [s] gap between pulses of one hand


#: Links whose mass and inertia are scaled together (paper §IV-E).
MASS_LINKS: tuple[str, ...] = (
    "pelvis",
    "torso_link",
    "left_hip_pitch_link",
    "right_hip_pitch_link",
    "left_knee_link",
    "right_knee_link",
)


@dataclass(frozen=True, kw_only=True)
class RandomisationConfig:
    """Table I. Each term is switched off by ``None`` (``spawn`` by False); `off()` is all off."""

    noise: NoiseConfig | None = field(default_factory=NoiseConfig)
    mass_scale: tuple[float, float] | None = (0.85, 1.15)  # one factor for all `mass_links`
    mass_links: tuple[str, ...] = MASS_LINKS
    friction: tuple[float, float] | None = (0.6, 0.9)  # absolute tangential friction
    base_push: BasePushConfig | None = field(default_factory=BasePushConfig)
    hand_push: HandPushConfig | None = field(default_factory=HandPushConfig)
    spawn: bool = True  # spawn in X_dom x Y_dom, track the closest plan

    @classmethod
    def off(cls) -> RandomisationConfig:
        return cls(
            noise=None, mass_scale=None, friction=None, base_push=None, hand_push=None, spawn=False
        )


@dataclass(frozen=True, kw_only=True)
class RewardConfig:
    """Table II. Gaussian kernels are ``exp(-e² / σ²)`` (mjlab's convention) with e² the mean
    squared error over joints, frames or contacts; weights multiply each kernel."""

    joint_pos_sigma: float = 0.3  # [rad]
    joint_pos_weight: float = 1.0
    com_sigma: float = 0.05  # [m]
    com_weight: float = 1.5
    ee_sigma: float = 0.05  # [m] hands, knees, feet relative to the base
    ee_weight: float = 2.0
    foot_force_sigma: float = 60.0  # [N]
    hand_force_sigma: float = 20.0  # [N]
    contact_force_weight: float = 1.0  # each of the foot and hand terms
    friction_cone_weight: float = -0.5  # squared hinge of (|f_t| - μ f_n) / (m g)
    friction_cone_mu: float = 0.6  # ours: the lowest friction Table I samples
    hip_contact_weight: float = -1.0
    pelvis_contact_weight: float = -3.0
    contact_ema_tau: float = 0.5  # [s] ours: "sustained" = lasting longer than brief brushes
    action_weight: float = -0.05
    action_rate_weight: float = -0.5
    alive_weight: float = 0.5


@dataclass(frozen=True, kw_only=True)
class TerminationConfig:
    """Root falling and excessive tilt, both relative to the reference (ours, BeyondMimic's),
    and torso contact with the testbed."""

    max_base_drop: float = 0.25  # [m] terminate when the base is this far below its reference
    max_tilt: float = 0.8  # [rad] angle between the base's and the reference's z axes
    # ours: a robot toppled onto the stairs leans on them with its base < 0.25 m low and
    # < 0.8 rad tilted (measured: 0.08-0.14 m, 0.57-0.6 rad), but its torso touches the
    # testbed, which no plan does (the planner keeps the torso clear of every obstacle)
    torso_contact: bool = True  # terminate when the torso touches the testbed


@dataclass(frozen=True, kw_only=True)
class ResetConfig:
    """Reference state initialisation (DeepMimic): start at a uniform random time of the plan."""

    random_phase: bool = True
    tail: float = 1.0  # [s] never start within this time of the plan's end


@dataclass(frozen=True, kw_only=True)
class TrackConfig:
    """Everything that defines a `G1ConfinedTrackEnv` besides its dataset and testbed."""

    sim: SimConfig = field(default_factory=SimConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    randomisation: RandomisationConfig = field(default_factory=RandomisationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    reset: ResetConfig = field(default_factory=ResetConfig)


def _override(obj: Any, changes: Mapping[str, Any], where: str) -> Any:
    names = {f.name: f for f in dataclasses.fields(obj)}
    kwargs = {}
    for key, value in changes.items():
        if key not in names:
            raise ValueError(f"unknown config field {where}{key!r}; valid: {sorted(names)}")
        current = getattr(obj, key)
        if isinstance(value, Mapping) and dataclasses.is_dataclass(current):
            value = _override(current, value, f"{where}{key}.")
        kwargs[key] = tuple(value) if isinstance(value, list) else value
    return dataclasses.replace(obj, **kwargs)


def make_config(
    config: TrackConfig | Mapping[str, Any] | None = None, *, dr: bool = True
) -> TrackConfig:
    """A `TrackConfig` from defaults, a config, or nested overrides such as
    ``{"reward": {"ee_weight": 3.0}, "sim": {"decimation": 2}}``; ``dr=False`` switches every
    randomisation off. Unknown fields raise ValueError naming the valid ones."""
    if config is None or isinstance(config, Mapping):
        cfg = _override(TrackConfig(), config or {}, "")
    elif isinstance(config, TrackConfig):
        cfg = config
    else:
        raise TypeError(f"config must be a TrackConfig or a mapping, not {type(config).__name__}")
    if not dr:
        cfg = dataclasses.replace(cfg, randomisation=RandomisationConfig.off())
    if cfg.action.feedforward not in FEEDFORWARD:
        raise ValueError(
            f"unknown action.feedforward {cfg.action.feedforward!r}; valid: {list(FEEDFORWARD)}"
        )
    if cfg.sim.decimation < 1 or cfg.sim.timestep <= 0:
        raise ValueError(f"sim.timestep must be > 0 and sim.decimation >= 1, got {cfg.sim}")
    return cfg
