"""Synthetic plans of realistic size, for tests and benchmarks only (`plan_kind="synthetic"`).

They have the shapes, units and structure of real plans (smooth joint motion, unit
quaternions, 3 s contact phases, positive normal forces) but no physical meaning.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from cwbp_gym.dataset.meta import RobotLayout
from cwbp_gym.dataset.plan import Feasibility, FrameReference, Plan
from cwbp_gym.robot.g1 import END_EFFECTORS, FOOT_FRAMES, PLANNING_FRAME_NAMES

__all__ = ["synthetic_layout", "synthetic_plan"]


def synthetic_layout(nu: int = 27) -> RobotLayout:
    """A G1-shaped layout (nq = 7 + nu) with placeholder joint names and +-2.5 rad limits."""
    return RobotLayout(
        nq=7 + nu,
        nv=6 + nu,
        nu=nu,
        joint_names=tuple(f"joint_{i:02d}" for i in range(nu)),
        end_effectors=END_EFFECTORS,
        contact_dims=tuple(6 if e in FOOT_FRAMES else 3 for e in END_EFFECTORS),
        planning_frames=PLANNING_FRAME_NAMES,
        joint_position_limits=tuple((-2.5, 2.5) for _ in range(nu)),
        torque_limits=tuple(88.0 for _ in range(nu)),
    )


def synthetic_plan(
    *,
    seed: int,
    layout: RobotLayout,
    duration: float = 15.0,
    rate: float = 50.0,
    phase_duration: float = 3.0,
    testbed: str = "Synthetic",
    sequence: str = "walk",
    knee_style: str = "default",
    initial_base_xy: tuple[float, float] = (-0.8, 0.0),
    job_spec: str | None = None,
) -> Plan:
    """A deterministic function of its arguments: T = duration * rate + 1 knots."""
    rng = np.random.default_rng(seed)
    T = round(duration * rate) + 1
    t = np.arange(T) / rate  # (T,) [s]
    P = int(np.ceil(duration / phase_duration))
    nq, nv, nu = layout.nq, layout.nv, layout.nu
    x0, y0 = initial_base_xy
    s = t / duration
    q = np.empty((T, nq))
    q[:, 0] = x0 + 1.6 * s  # [m] forward through the testbed
    q[:, 1] = y0 + 0.05 * np.sin(2 * np.pi * s)
    q[:, 2] = 0.70 + 0.05 * np.cos(2 * np.pi * 3 * s)
    yaw = 0.1 * np.sin(2 * np.pi * s)
    q[:, 3:7] = np.stack([np.zeros(T), np.zeros(T), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    freq = rng.uniform(0.1, 0.5, nu)
    amp = rng.uniform(0.1, 0.8, nu)
    phase = rng.uniform(0, 2 * np.pi, nu)
    q[:, 7:] = amp * np.sin(2 * np.pi * freq * t[:, None] + phase)  # [rad]
    v = np.zeros((T, nv))
    v[:, :3] = np.gradient(q[:, :3], t, axis=0)
    v[:, 5] = np.gradient(yaw, t)
    v[:, 6:] = amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t[:, None] + phase)
    tau = 20.0 * np.sin(2 * np.pi * freq * t[:-1, None] + phase + 1.0) * rng.uniform(0.5, 1, nu)
    phase_index = np.minimum((t // phase_duration).astype(np.int16), P - 1)
    n_ee = len(layout.end_effectors)
    active = rng.random((P, n_ee)) < 0.6
    active[:, 0] |= ~active[:, 1]  # a foot is always down
    normals = np.where(active[..., None], np.array([0.0, 0.0, 1.0]), 0.0)
    knot_active = active[phase_index[:-1]]  # (T-1, n_ee)
    forces = {}
    for j, (ee, dim) in enumerate(zip(layout.end_effectors, layout.contact_dims, strict=True)):
        w = np.zeros((T - 1, dim))
        w[:, 2] = 150.0 + 20.0 * np.sin(t[:-1] + j)  # [N] normal force
        w[:, :2] = rng.normal(0.0, 5.0, (T - 1, 2))
        if dim == 6:
            w[:, 3:] = rng.normal(0.0, 1.0, (T - 1, 3))  # [N m]
        forces[ee] = w * knot_active[:, j : j + 1]
    refs = {}
    for k, frame in enumerate(layout.planning_frames):
        base = np.array([x0, y0, 0.3 + 0.1 * k])
        cp = base + np.cumsum(rng.normal(0.0, 0.05, (P, 4, 3)), axis=1)  # (S=P, d+1=4, 3) [m]
        cp[:, :, 0] += np.linspace(0, 1.6, P)[:, None]
        refs[frame] = FrameReference(
            control_points=cp, segment_times=np.linspace(0.0, t[-1], P + 1)
        )
    feasible = bool(rng.random() < 0.8)
    pen = float(rng.uniform(0, 0.02) if feasible else rng.uniform(0.03, 0.1))
    spec = job_spec or json.dumps({"seed": seed, "synthetic": True}, sort_keys=True)
    digest = hashlib.sha256(spec.encode()).hexdigest()
    return Plan(
        job_id=digest[:16],
        spec_hash=digest,
        job_spec=spec,
        testbed=testbed,
        sequence=sequence,
        knee_style=knee_style,
        initial_base_xy=np.array(initial_base_xy, dtype=float),
        seed=seed,
        plan_kind="synthetic",
        t=t,
        q=q,
        v=v,
        tau=tau,
        com=q[:, :3] + np.array([0.0, 0.0, 0.05]),
        contact_forces=forces,
        phase_index=phase_index,
        active_contacts=active,
        contact_normals=normals,
        frame_refs=refs,
        feasibility=Feasibility(
            feasible=feasible,
            reason="" if feasible else f"penetration {pen:.3f} m > 0.025 m",
            dynamics_defect=float(rng.uniform(1e-6, 1e-4)),
            max_penetration=pen,
            joint_limit_violation=0.0,
            torque_limit_violation=0.0,
            friction_cone_violation=0.0,
        ),
        solve_times={
            "stage1": float(rng.uniform(5, 20)),
            "stage2": float(rng.uniform(50, 120)),
            "stage3_pass1": float(rng.uniform(20, 60)),
            "stage3_pass2": float(rng.uniform(20, 90)),
        },
        solver_iterations={
            "stage2": int(rng.integers(5, 40)),
            "stage3_pass1": int(rng.integers(10, 80)),
            "stage3_pass2": int(rng.integers(10, 80)),
        },
    )
