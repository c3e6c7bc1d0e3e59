"""`Plan`: one whole-body reference plan in memory, the type the planner writes and envs read.

Shapes use T = number of knots, P = number of contact phases, n_ee = number of end
effectors, S = Bezier segments of a frame, d = its degree. States live on the T knots;
torques and contact forces are held constant on the T - 1 intervals [t_k, t_{k+1}).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any

import numpy as np

from cwbp_gym.dataset.meta import RobotLayout
from cwbp_gym.errors import DatasetError

__all__ = ["PLAN_KINDS", "Feasibility", "FrameReference", "Plan", "check_plan", "plans_equal"]

#: "dynamic": Stage-3 plan consistent with the full dynamics; "kinematic-guide-ik": Stage-2
#: guides tracked by inverse kinematics (no torques or forces); "synthetic": test fixtures only.
PLAN_KINDS = ("dynamic", "kinematic-guide-ik", "synthetic")


@dataclass(frozen=True, kw_only=True, eq=False)
class FrameReference:
    """A planning frame's piecewise Bezier path (Stages 1-2), re-evaluable at any time.

    Segment i covers [segment_times[i], segment_times[i+1]] with local parameter
    s = (t - t_i) / (t_{i+1} - t_i) and B(s) = sum_j C(d, j) s^j (1-s)^(d-j) P_ij.
    """

    control_points: np.ndarray  # (S, d+1, 3) [m] world positions
    segment_times: np.ndarray  # (S+1,) [s] strictly increasing breakpoints

    def evaluate(self, t: np.ndarray | float) -> np.ndarray:
        """Positions at times `t` (clamped to the curve's span): (len(t), 3) [m]."""
        from cwbp_gym import bezier

        return bezier.evaluate(self.control_points, self.segment_times, t)


@dataclass(frozen=True, kw_only=True)
class Feasibility:
    """Verdict and metrics of a plan; NaN marks a metric that was not computed."""

    feasible: bool
    reason: str  # "" when feasible, else why not (e.g. "penetration 0.031 m > 0.025 m")
    dynamics_defect: float  # max_k ||x_{k+1} (-) f(x_k, u_k)||_inf [m, rad, m/s, rad/s]
    max_penetration: float  # [m] largest environment or self penetration depth, >= 0
    joint_limit_violation: float  # [rad] largest excursion of q[7:] beyond its limits, >= 0
    torque_limit_violation: float  # [N m] largest |tau| beyond its limit, >= 0
    friction_cone_violation: float  # [N] largest tangential force beyond mu * normal force, >= 0


@dataclass(frozen=True, kw_only=True, eq=False)
class Plan:
    """One reference plan. Arrays are float64 unless noted; see docs/dataset.md."""

    # provenance (stamped by the build driver from the job spec)
    job_id: str  # 16 hex digits, prefix of spec_hash; the plan's group name
    spec_hash: str  # sha256 hex of the canonical job-spec JSON
    job_spec: str  # canonical job-spec JSON
    testbed: str
    sequence: str
    knee_style: str
    initial_base_xy: np.ndarray  # (2,) [m] world x, y of the base at t = 0
    seed: int  # RNG seed the planner used, derived from spec_hash
    plan_kind: str  # one of PLAN_KINDS
    # trajectories
    t: np.ndarray  # (T,) [s] knot times from 0, strictly increasing
    q: np.ndarray  # (T, nq) base [m] + quaternion (x, y, z, w), then joints [rad]
    v: np.ndarray  # (T, nv) base twist in the base frame [m/s, rad/s], then joints [rad/s]
    tau: np.ndarray | None  # (T-1, nu) [N m] joint torques; None for kinematic plans
    com: np.ndarray  # (T, 3) [m] centre of mass in the world frame
    contact_forces: Mapping[str, np.ndarray] | None  # ee -> (T-1, 6 or 3) [N, N m] world-aligned
    phase_index: np.ndarray  # (T,) int16 contact phase of each knot, 0..P-1 non-decreasing
    active_contacts: np.ndarray  # (P, n_ee) bool, which end effectors touch a surface
    contact_normals: np.ndarray  # (P, n_ee, 3) unit world normals; zeros where inactive
    frame_refs: Mapping[str, FrameReference]  # planning frame -> Bezier reference
    feasibility: Feasibility
    solve_times: Mapping[str, float] = field(default_factory=dict)  # stage -> wall time [s]
    solver_iterations: Mapping[str, int] = field(default_factory=dict)  # stage -> iterations

    @property
    def base_pose(self) -> np.ndarray:
        """(T, 7) base position [m] and quaternion (x, y, z, w): a view of q[:, :7]."""
        return self.q[:, :7]

    @property
    def n_knots(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_phases(self) -> int:
        return int(self.active_contacts.shape[0])

    @property
    def duration(self) -> float:
        """[s] time of the last knot."""
        return float(self.t[-1])

    @property
    def total_solve_time(self) -> float:
        """[s] sum of the per-stage solve times."""
        return float(sum(self.solve_times.values()))

    @cached_property
    def spec(self) -> Mapping[str, Any]:
        """The job spec `job_spec` as a table (testbed and sequence hashes,
        ``planner_config``, ...); empty when it is not a JSON table (a plan made outside
        ``build-dataset`` may carry any string)."""
        try:
            spec = json.loads(self.job_spec)
        except ValueError:
            return {}
        return spec if isinstance(spec, dict) else {}


def check_plan(plan: Plan, layout: RobotLayout) -> None:
    """Raise one DatasetError listing every way `plan` disagrees with the schema and `layout`."""
    f: list[str] = []
    T = plan.t.shape[0] if plan.t.ndim == 1 else -1
    P, n_ee = plan.active_contacts.shape[0], len(layout.end_effectors)

    def shape(name: str, arr: np.ndarray, want: tuple[int, ...]) -> None:
        if arr.shape != want:
            f.append(f"{name} has shape {arr.shape}, expected {want}")
        elif arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            f.append(f"{name} has non-finite values")

    if T < 2 or not np.all(np.diff(plan.t) > 0):
        f.append("t must be 1-D with >= 2 strictly increasing knots")
    shape("initial_base_xy", plan.initial_base_xy, (2,))
    shape("q", plan.q, (T, layout.nq))
    shape("v", plan.v, (T, layout.nv))
    shape("com", plan.com, (T, 3))
    shape("phase_index", plan.phase_index, (T,))
    shape("active_contacts", plan.active_contacts, (P, n_ee))
    shape("contact_normals", plan.contact_normals, (P, n_ee, 3))
    if plan.plan_kind not in PLAN_KINDS:
        f.append(f"plan_kind {plan.plan_kind!r} not in {PLAN_KINDS}")
    dynamic = plan.plan_kind != "kinematic-guide-ik"
    if (plan.tau is None or plan.contact_forces is None) and dynamic:
        f.append(f"a {plan.plan_kind!r} plan needs tau and contact_forces")
    if plan.tau is not None:
        shape("tau", plan.tau, (T - 1, layout.nu))
    if plan.contact_forces is not None:
        if set(plan.contact_forces) != set(layout.end_effectors):
            f.append(f"contact_forces keys {sorted(plan.contact_forces)} != end effectors")
        for ee, d in layout.contact_dim.items():
            if ee in plan.contact_forces:
                shape(f"contact_forces[{ee}]", plan.contact_forces[ee], (T - 1, d))
    if plan.phase_index.dtype.kind not in "iu" or plan.active_contacts.dtype != np.bool_:
        f.append("phase_index must be integer and active_contacts bool")
    elif T > 1 and P > 0 and plan.phase_index.shape == (T,):
        pi = plan.phase_index
        if pi.min() < 0 or pi.max() >= P or np.any(np.diff(pi) < 0):
            f.append(f"phase_index must be non-decreasing within 0..{P - 1}")
    if set(plan.frame_refs) != set(layout.planning_frames):
        f.append(f"frame_refs {sorted(plan.frame_refs)} != planning frames")
    for name, ref in plan.frame_refs.items():
        cp, ts = ref.control_points, ref.segment_times
        if cp.ndim != 3 or cp.shape[2] != 3 or ts.shape != (cp.shape[0] + 1,):
            f.append(f"frame_refs[{name}]: control points {cp.shape}, times {ts.shape}")
        elif not np.all(np.diff(ts) > 0):
            f.append(f"frame_refs[{name}]: segment_times not increasing")
    if len(plan.job_id) != 16 or not plan.spec_hash.startswith(plan.job_id):
        f.append(f"job_id {plan.job_id!r} must be the 16-digit prefix of spec_hash")
    for name in ("testbed", "sequence", "knee_style"):
        val = getattr(plan, name)
        if not val or not val.isascii() or len(val) > 64:
            f.append(f"{name} {val!r} must be non-empty ASCII of <= 64 characters")
    if f:
        raise DatasetError(f"plan {plan.job_id!r} does not fit the schema: " + "; ".join(f))


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, FrameReference) and isinstance(b, FrameReference):
        return _same(a.control_points, b.control_points) and _same(a.segment_times, b.segment_times)
    if isinstance(a, Feasibility) and isinstance(b, Feasibility):
        return all(_same(getattr(a, x.name), getattr(b, x.name)) for x in fields(Feasibility))
    return type(a) is type(b) and a == b


def plans_equal(a: Plan, b: Plan) -> bool:
    """True when every field of `a` and `b` is identical (arrays bitwise, NaN == NaN)."""
    return all(_same(getattr(a, x.name), getattr(b, x.name)) for x in fields(Plan))
