"""Stage 1 (paper §IV-A, eq. 5): smooth, reachable, environment-collision-free Bezier paths
of the planning frames (torso, palms, knees, feet), solved with CasADi/IPOPT.

Every frame's path is a chain of degree-7 Bezier segments on a time grid shared by all
frames (`cwbp_planner.guides.grid`); contacts, holds, goals, rest at contacts, departure and
approach along surface normals and C2 continuity are built into the chains
(`cwbp_planner.guides.chains`). Inequalities, all screened (`cwbp_planner.guides.nlp`):

* ``region``: every control point of a moving frame inside its segment's padded free
  region (the convex-hull property keeps the whole curve there);
* ``reach``: ``H (p_frame − p_torso) ≤ h`` at every control point
  (`cwbp_planner.guides.reachability`).

Cost ``w1 · path_len_dynamics + w2 · RigL``: per moving segment of duration T [s] the
velocity energy ``d Σ|ΔP|² / T`` plus ``accel_weight · Σ|Δ²P|² / T³`` (a smooth path
length); the soft knee-style goals ``knee_goal_weight · |P_d − goal|²``; and RigL,
``log(ε + var)`` of the squared knee–foot distance over the control points (a relaxation
of the rigid shank; the variance as an epigraph variable).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp

from cwbp_gym.errors import CwbpError, PlanInfeasible
from cwbp_gym.registry import Sequence, Testbed
from cwbp_gym.robot import PLANNING_FRAME_NAMES
from cwbp_planner.guides import nlp
from cwbp_planner.guides.chains import DEGREE, Chains, build_chains
from cwbp_planner.guides.grid import SegmentGrid, build_grid
from cwbp_planner.guides.reachability import reachable_sets
from cwbp_planner.guides.regions import (
    REGION_SOURCES,
    Polytope,
    RegionSource,
    guide_polytopes,
    project,
)
from cwbp_planner.guides.schedule import FrameSchedule, frame_schedules
from cwbp_planner.guides.types import KinematicGuide

#: The planning frames Stages 1-2 guide, in the robot module's order.
FRAMES: tuple[str, ...] = PLANNING_FRAME_NAMES
RIGL_EPS = 1e-6  # [m⁴] keeps RigL's log finite for a perfectly rigid shank
#: Environment variable giving `GuideConfig.regions` its default, so that a whole run
#: (``cwbp-planner benchmark``, ``build-dataset``, their worker processes) plans with one
#: region source without a flag: ``CWBP_REGIONS=computed`` or ``registry``.
REGIONS_ENV = "CWBP_REGIONS"


def default_region_source() -> RegionSource:
    """``$CWBP_REGIONS`` if set, else ``"auto"`` (hand-written regions where the testbed
    file gives them, IRIS regions for the other frame groups)."""
    value = os.environ.get(REGIONS_ENV, "auto")
    if value not in REGION_SOURCES:
        raise CwbpError(f"${REGIONS_ENV}={value!r} is not a region source; valid: {REGION_SOURCES}")
    return value  # type: ignore[return-value]


@dataclass(frozen=True, kw_only=True)
class GuideConfig:
    """Stage 1-2 settings (lengths in metres, times in seconds)."""

    w1: float = 1.0  # path length / derivative cost weight [1/(m² s)]
    accel_weight: float = 0.1  # acceleration energy relative to velocity energy [s²]
    w2: float = 1e-2  # RigL weight (cost units per log m⁴)
    #: Knee-sole distance band [m] at every pair of knee/foot control points (None: off).
    #: RigL alone (w2 = 0.01) let the distance collapse to 1-2 cm mid-swing on every
    #: testbed, a guide no rigid shank can follow; raising w2 to 0.1 fixed some sequences
    #: and made IPOPT fail on others. The band holds the 0.347 m standing shank and the
    #: knee styles' 0.347-0.360 m within a few centimetres of ankle motion.
    shank_band: tuple[float, float] | None = (0.30, 0.37)
    knee_goal_weight: float = 1e3  # soft (knee style) goal: weight of |P − goal|² [1/m²]
    use_knees: bool = True  # False: the "spline avoid env w/o knee" baseline
    stage2: bool = True  # False: the "w/o Stage 2" ablation
    min_segment_fraction: float = 0.2  # shortest segment as a fraction of its phase
    tol: float = 1e-6  # IPOPT tol (scaled KKT error)
    constr_viol_tol: float = 1e-8  # IPOPT constraint violation tolerance [m]
    max_iter: int = 500  # IPOPT iterations per solve
    screen_margin: float = 0.1  # rows with slack below this [m] are imposed (see nlp)
    max_rounds: int = 5  # screening rounds per stage
    alpha_margin: float = 0.5  # Stage 2: DCOL pairs with α below 1 + this are imposed
    alpha_min: float = 1.0  # Stage 2: the imposed α(β) ≥ alpha_min
    dcol_curvature: bool = True  # Stage 2: DCOL's curvature (finite differences) in the Hessian
    dcol_samples: int = 0  # Stage 2: interior sample times per segment with α ≥ alpha_min too
    #: Free regions: "registry" (the testbed file's), "computed" (IRIS from the obstacles,
    #: `cwbp_planner.guides.iris`) or "auto" (the file's where it gives any for a frame
    #: group, else computed); default ``$CWBP_REGIONS``, else "auto".
    regions: RegionSource = field(default_factory=default_region_source)

    warm_mu_init: float = 1e-4  # IPOPT barrier parameter when warm-starting
    warm_push: float = 1e-6  # IPOPT warm_start_(mult_)bound_push

    def __post_init__(self) -> None:
        if self.regions not in REGION_SOURCES:
            raise CwbpError(f"unknown region source {self.regions!r}; valid: {REGION_SOURCES}")

    def ipopt_warm(self) -> dict:
        """IPOPT options added for a warm start."""
        return {
            "warm_start_init_point": "yes",
            "mu_init": self.warm_mu_init,
            "warm_start_bound_push": self.warm_push,
            "warm_start_mult_bound_push": self.warm_push,
        }

    def ipopt(self) -> dict:
        """IPOPT options of every solve."""
        return {
            "print_level": 0,
            "sb": "yes",
            "tol": self.tol,
            "max_iter": self.max_iter,
            "constr_viol_tol": self.constr_viol_tol,
            "mu_strategy": "adaptive",
        }


@dataclass
class GuideProblem:
    """The Stage-1 problem: schedules, grid, chains, padded regions and the NLP."""

    frames: tuple[str, ...]
    schedules: dict[str, FrameSchedule]
    polys: dict[str, list[Polytope]]
    grid: SegmentGrid
    chains: Chains
    nlp: nlp.NLP
    z0: np.ndarray
    solutions: dict[str, nlp.Solution] = field(default_factory=dict)

    def offsets(self) -> dict[str, int]:
        """Each frame's first column in `point_matrix`."""
        sizes = np.cumsum([0] + [len(self.chains.points[f]) for f in self.frames])
        return {f: int(k) for f, k in zip(self.frames, sizes, strict=False)}

    def point_matrix(self) -> ca.SX:
        """All unique control points (3, N) [m] as SX of ``nlp.z``, frames in order."""
        return ca.horzcat(*[p for f in self.frames for p in self.chains.points[f]])

    def guide(self, z: np.ndarray) -> KinematicGuide:
        """The `KinematicGuide` of decision vector ``z``."""
        off = self.offsets()
        pts = np.asarray(ca.Function("X", [self.nlp.z], [self.point_matrix()])(z))
        cps = {f: pts[:, off[f] + self.chains.ids[f]].transpose(1, 2, 0) for f in self.frames}
        names = {
            f: [self.polys[f][r].name if r is not None else "" for r in self.grid.region[f]]
            for f in self.frames
        }
        return KinematicGuide(
            control_points=cps,
            segment_times=self.grid.times.copy(),
            regions=names,
            phase_of_segment=self.grid.phase_of.copy(),
            stats={k: s.stats for k, s in self.solutions.items()},
        )


def _linear_rows(problem_pts: tuple[ca.SX, ca.SX], rows: list[tuple[np.ndarray, list, float]]):
    """``G z ≤ h`` from rows (coefficients (k,), point-coordinate indices (k,), rhs)."""
    X, z = problem_pts
    J, c = ca.Function("M", [z], [ca.jacobian(X, z), X])(np.zeros(z.numel()))
    J, c = sp.csr_matrix(J.sparse()), np.asarray(c).ravel()
    data, ri, ci, rhs = [], [], [], []
    for r, (coef, idx, b, _) in enumerate(rows):
        data += list(coef)
        ci += list(idx)
        ri += [r] * len(idx)
        rhs.append(b)
    R = sp.csr_matrix((data, (ri, ci)), shape=(len(rows), X.numel()))
    return (R @ J).tocsr(), np.asarray(rhs) - R @ c, [row[3] for row in rows]


def build_stage1(
    testbed: Testbed, sequence: Sequence, initial_base_xy, cfg: GuideConfig
) -> GuideProblem:
    """The Stage-1 problem of ``sequence`` on ``testbed`` from ``initial_base_xy`` [m]."""
    frames = FRAMES if cfg.use_knees else tuple(f for f in FRAMES if "knee" not in f)
    surfaces = {f: sorted({s for p in sequence.phases for s in _surfaces(p, f)}) for f in frames}
    polys = guide_polytopes(testbed, sequence, initial_base_xy, frames, surfaces, cfg.regions)
    schedules = frame_schedules(
        testbed, sequence, initial_base_xy, frames, project=lambda f, x: project(polys[f], x, 0.02)
    )
    grid = build_grid(
        schedules, polys, [p.duration for p in sequence.phases], cfg.min_segment_fraction
    )
    ch = build_chains(schedules, grid, DEGREE)
    reach = reachable_sets(testbed.joint_limits or None)
    problem = GuideProblem(frames, schedules, polys, grid, ch, None, np.zeros(0))  # type: ignore[arg-type]
    z = ch.z
    off = problem.offsets()
    X = ca.vec(problem.point_matrix())  # (3N, 1)
    region_rows, reach_rows, seen = [], [], set()
    for f in frames:
        for s in np.flatnonzero(ch.moving[f]):
            poly = polys[f][grid.region[f][s]]
            for k in set(ch.ids[f][s].tolist()):
                if ch.const[f][k] is None and (f, k, poly.name) not in seen:
                    seen.add((f, k, poly.name))
                    idx = [3 * (off[f] + k) + a for a in range(3)]
                    region_rows += [
                        (poly.A[r], idx, poly.b[r], f"{f} s{s} p{k} {poly.name}[{r}]")
                        for r in range(len(poly.b))
                    ]
        if f not in reach:
            continue
        H, h = reach[f].H, reach[f].h
        for s in range(len(grid.phase_of)):
            for kf, kt in zip(ch.ids[f][s], ch.ids["torso"][s], strict=True):
                both_const = ch.const[f][kf] is not None and ch.const["torso"][kt] is not None
                if both_const or (f, kf, kt) in seen:
                    continue
                seen.add((f, kf, kt))
                idx = [3 * (off[f] + kf) + a for a in range(3)] + [
                    3 * (off["torso"] + kt) + a for a in range(3)
                ]
                reach_rows += [
                    (np.concatenate([H[r], -H[r]]), idx, h[r], f"{f} s{s} p{kf} t{kt} [{r}]")
                    for r in range(len(h))
                ]
    cost, g, lbg, ubg, zs, z0, lbz = _cost(problem, cfg)
    z_all = ca.vertcat(z, *zs)
    families = [
        nlp.linear_family(name, *_linear_rows((X, z_all), rows))
        for name, rows in (("region", region_rows), ("reach", reach_rows))
        if rows
    ]
    problem.nlp = nlp.NLP(
        z_all, cost, g, np.asarray(lbg), np.asarray(ubg), np.concatenate([ch.lbz, lbz]), families
    )
    problem.z0 = np.concatenate([ch.z0, z0])
    return problem


def _surfaces(phase, frame: str) -> list[str]:
    c, g = phase.contact(frame), phase.goal(frame)
    return [x for x in (c.surface if c else None, g.surface if g else None) if x]


def _cost(problem: GuideProblem, cfg: GuideConfig):
    """Objective, nonlinear rows (RigL epigraph) and their extra variables."""
    ch, T = problem.chains, problem.grid.times
    d = ch.degree
    cost = 0
    for f in problem.frames:
        for s in np.flatnonzero(ch.moving[f]):
            P = ca.horzcat(*ch.segment(f, s))
            dur = T[s + 1] - T[s]
            d1 = P[:, 1:] - P[:, :-1]
            d2 = d1[:, 1:] - d1[:, :-1]
            cost += cfg.w1 * (ca.sumsqr(d1) * d / dur + cfg.accel_weight * ca.sumsqr(d2) / dur**3)
    for f, k, goal in ch.soft_goals:
        cost += cfg.knee_goal_weight * ca.sumsqr(ch.points[f][k] - ca.DM(goal))
    g, lbg, ubg, zs, z0, lbz = [], [], [], [], [], []
    if cfg.use_knees and (cfg.w2 > 0 or cfg.shank_band is not None):
        for side in ("left", "right"):
            kn, ft = f"{side}_knee", f"{side}_foot"
            pairs = sorted(
                {
                    (a, b)
                    for s in range(len(T) - 1)
                    for a, b in zip(ch.ids[kn][s], ch.ids[ft][s], strict=True)
                }
            )
            d2 = ca.vertcat(*[ca.sumsqr(ch.points[kn][a] - ch.points[ft][b]) for a, b in pairs])
            if cfg.shank_band is not None:
                lo, hi = cfg.shank_band
                g.append(d2)
                lbg += [lo**2] * d2.numel()
                ubg += [hi**2] * d2.numel()
            if cfg.w2 <= 0:
                continue
            mean, var = ca.SX.sym(f"rigl_mean_{side}"), ca.SX.sym(f"rigl_var_{side}")
            zs += [mean, var]
            z0 += [0.12, 1e-4]
            lbz += [-np.inf, 0.0]
            g.append(var - ca.sumsqr(d2 - mean) / d2.numel())  # var ≥ mean squared deviation
            lbg.append(0.0)
            ubg.append(np.inf)
            cost += cfg.w2 * ca.log(RIGL_EPS + var)
    return cost, ca.vertcat(*g) if g else ca.SX(0, 1), lbg, ubg, zs, z0, lbz


def solve_stage1(problem: GuideProblem, cfg: GuideConfig) -> KinematicGuide:
    """Solve Stage 1; raises `PlanInfeasible` when IPOPT fails."""
    sol = nlp.solve(
        problem.nlp,
        problem.z0,
        options=cfg.ipopt(),
        warm_options=cfg.ipopt_warm(),
        margin=cfg.screen_margin,
        max_rounds=cfg.max_rounds,
        stage="stage1",
    )
    problem.solutions["stage1"] = sol
    if not sol.stats.success:
        raise PlanInfeasible(f"IPOPT: {sol.stats.status}", stage="stage1")
    return problem.guide(sol.z)
