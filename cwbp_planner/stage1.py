"""Stage 1 (paper §IV-A, eq. 5): smooth, reachable, environment-collision-free Bezier paths
of the planning frames (torso, palms, knees, feet), solved with CasADi/IPOPT.

Every frame's path is a chain of degree-7 Bezier segments on a time grid shared by all
frames (each phase split into as many segments as its longest region chain, in proportion
to path length). Constraints: C2 continuity; every control point of a moving frame inside
its segment's padded free region; contact and held frames fixed; goals reached; zero
velocity and acceleration at contacts, the start and the end; departure from and approach
to a contact along the surface normal; reachability ``H (p_frame − p_torso) ≤ h`` at every
control point. Cost: ``w1 · path_len_dynamics + w2 · RigL`` (the log of the variance of
the squared knee–foot distance: a relaxation of the rigid shank).

The formulation is a `GuideProblem` so that Stage 2 adds its constraints to the same
problem and warm-starts from Stage 1's primal-dual solution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from cwbp_gym.errors import PlanInfeasible
from cwbp_gym.registry import Sequence, Testbed
from cwbp_planner.guide import KinematicGuide, SolveStats
from cwbp_planner.reachability import ReachableSet, reachable_sets
from cwbp_planner.regions import Polytope, frame_polytopes, region_path
from cwbp_planner.schedule import FrameSchedule, frame_schedules

DEGREE = 7
FRAMES: tuple[str, ...] = (
    "torso", "left_palm", "right_palm", "left_knee", "right_knee", "left_foot", "right_foot",
)  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class GuideConfig:
    """Stage 1-2 settings."""

    w1: float = 1.0  # path length / derivative cost weight
    w2: float = 1e-2  # RigL weight
    use_knees: bool = True  # False: the "spline avoid env w/o knee" baseline
    min_segment_fraction: float = 0.2  # shortest segment as a fraction of its phase
    ipopt_tol: float = 1e-6
    max_iter: int = 500
    stage2: bool = True  # False: the "w/o Stage 2" ablation


@dataclass
class GuideProblem:
    opti: ca.Opti
    frames: tuple[str, ...]
    points: dict[str, list[ca.MX]]  # frame -> per segment (3, DEGREE + 1)
    segment_times: np.ndarray
    phase_of_segment: np.ndarray
    regions: dict[str, list[str]]
    initial: dict[str, list[np.ndarray]]
    schedules: dict[str, FrameSchedule]
    stats: dict[str, SolveStats] = field(default_factory=dict)

    def control_points(self, sol=None) -> dict[str, np.ndarray]:
        value = (lambda x: sol.value(x)) if sol is not None else None
        out = {}
        for f, segs in self.points.items():
            out[f] = np.stack([np.asarray(value(p)).T if value else self.initial[f][i].T
                               for i, p in enumerate(segs)])  # fmt: skip
        return out


def _segment_grid(schedules, polys, sequence, cfg):
    """Shared segment times, the phase of each segment, each frame's region per segment and
    its region polyline per moving phase."""
    times, phase_of, regions = [0.0], [], {f: [] for f in schedules}
    polylines: dict[str, dict[int, list]] = {f: {} for f in schedules}
    for i, phase in enumerate(sequence.phases):
        paths = {}
        for f, sch in schedules.items():
            if sch.fixed[i]:
                paths[f] = ([None], [0.0])
            else:
                idx, lengths, pts = region_path(
                    polys[f], sch.start_estimate[i], sch.end_estimate[i]
                )
                paths[f] = (idx, lengths)
                polylines[f][i] = pts
        dominant = max(paths, key=lambda f: (len(paths[f][0]), sum(paths[f][1])))
        k = len(paths[dominant][0])
        lengths = np.maximum(np.asarray(paths[dominant][1]), 1e-6)
        frac = lengths / lengths.sum()
        frac = np.maximum(frac, cfg.min_segment_fraction)
        frac /= frac.sum()
        t0 = times[-1]
        times += list(t0 + np.cumsum(frac) * phase.duration)
        phase_of += [i] * k
        for f, (path, _) in paths.items():
            n = len(path)
            regions[f] += [path[min(int(j * n / k), n - 1)] for j in range(k)]
    return np.asarray(times), np.asarray(phase_of), regions, polylines


def build_stage1(
    testbed: Testbed, sequence: Sequence, initial_base_xy, cfg: GuideConfig
) -> GuideProblem:
    """The Stage-1 problem of ``sequence`` on ``testbed`` from ``initial_base_xy`` [m].

    Fixed segments are not decision variables: a contact is a constant, a held frame one
    3-vector variable per phase; this keeps the equality constraints independent."""
    frames = FRAMES if cfg.use_knees else tuple(f for f in FRAMES if "knee" not in f)
    schedules = frame_schedules(testbed, sequence, initial_base_xy, frames)
    polys = {f: frame_polytopes(testbed, f, schedules[f].surfaces) for f in frames}
    times, phase_of, region_idx, polylines = _segment_grid(schedules, polys, sequence, cfg)
    reach = reachable_sets(testbed.joint_limits or None)
    opti = ca.Opti()
    n_seg = len(times) - 1
    initial = {f: schedules[f].initial_guess(times, phase_of, DEGREE, polylines[f]) for f in frames}
    points: dict[str, list] = {}
    for f in frames:
        sch = schedules[f]
        sch.bind(phase_of)
        held: dict[int, ca.MX] = {}
        segs = []
        for s in range(n_seg):
            i = int(phase_of[s])
            if sch.contact[i] is not None:
                segs.append(ca.repmat(ca.DM(sch.contact[i]), 1, DEGREE + 1))
            elif sch.fixed[i]:
                if i not in held:
                    held[i] = opti.variable(3)
                    opti.set_initial(held[i], initial[f][s][:, 0])
                segs.append(ca.repmat(held[i], 1, DEGREE + 1))
            else:
                var = opti.variable(3, DEGREE + 1)
                opti.set_initial(var, initial[f][s])
                segs.append(var)
        points[f] = segs
    names = {f: [polys[f][r].name if r is not None else "" for r in region_idx[f]] for f in frames}
    cost = 0
    for f in frames:
        sch, P = schedules[f], points[f]
        for s in range(n_seg):
            i = int(phase_of[s])
            if sch.fixed[i]:
                continue
            dur = times[s + 1] - times[s]
            d1 = P[s][:, 1:] - P[s][:, :-1]
            d2 = d1[:, 1:] - d1[:, :-1]
            cost += cfg.w1 * (ca.sumsqr(d1) * DEGREE / dur + 0.1 * ca.sumsqr(d2) / dur**3)
            poly: Polytope = polys[f][region_idx[f][s]]
            opti.subject_to(
                ca.vec(ca.DM(poly.A) @ P[s] - ca.repmat(ca.DM(poly.b), 1, DEGREE + 1)) <= 0
            )
        for s in range(n_seg):
            i = int(phase_of[s])
            torso_fixed = schedules["torso"].fixed[i]
            if f in reach and not (sch.fixed[i] and torso_fixed):
                _reach(opti, reach[f], P[s], points["torso"][s])
        _continuity(opti, P, times, [sch.fixed[int(phase_of[s])] for s in range(n_seg)])
        sch.boundary_constraints(opti, P, times, phase_of, DEGREE)
    if cfg.use_knees and cfg.w2 > 0:
        for side in ("left", "right"):
            k, ft = ca.horzcat(*points[f"{side}_knee"]), ca.horzcat(*points[f"{side}_foot"])
            d2 = ca.sum1((k - ft) ** 2)  # squared knee-foot distance per control point
            mean, var = opti.variable(), opti.variable()
            opti.set_initial(mean, 0.12)
            opti.set_initial(var, 1e-3)
            # Epigraph form keeps the Hessian sparse: var >= mean squared deviation.
            opti.subject_to(var >= ca.sumsqr(d2 - mean) / d2.numel())
            cost += cfg.w2 * ca.log(1e-4 + var)
    opti.minimize(cost)
    return GuideProblem(opti, frames, points, times, phase_of, names, initial, schedules)


def _reach(opti: ca.Opti, rs: ReachableSet, P: ca.MX, T: ca.MX) -> None:
    H, h = ca.DM(rs.H), ca.DM(rs.h)
    opti.subject_to(ca.vec(H @ (P - T) - ca.repmat(h, 1, P.shape[1])) <= 0)


def _continuity(opti: ca.Opti, P: list, times: np.ndarray, fixed: list[bool]) -> None:
    """C2 joints between consecutive segments (skipped between two fixed segments)."""
    for s in range(len(P) - 1):
        if fixed[s] and fixed[s + 1]:
            continue
        ta, tb = times[s + 1] - times[s], times[s + 2] - times[s + 1]
        a, b = P[s], P[s + 1]
        opti.subject_to(a[:, -1] == b[:, 0])
        opti.subject_to((a[:, -1] - a[:, -2]) / ta == (b[:, 1] - b[:, 0]) / tb)
        opti.subject_to((a[:, -1] - 2 * a[:, -2] + a[:, -3]) / ta**2
                        == (b[:, 2] - 2 * b[:, 1] + b[:, 0]) / tb**2)  # fmt: skip


def solve(
    problem: GuideProblem,
    cfg: GuideConfig,
    stage: str = "stage1",
    warm: dict | None = None,
    expand: bool = True,
) -> KinematicGuide:
    """Solve with IPOPT (optionally warm-started: ``{"x": ..., "lam_g": ...}``)."""
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": cfg.ipopt_tol, "expand": expand,
            "ipopt.max_iter": cfg.max_iter, "ipopt.sb": "yes"}  # fmt: skip
    if warm is not None:
        opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                     "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9})  # fmt: skip
        problem.opti.set_initial(problem.opti.x, warm["x"])
        problem.opti.set_initial(problem.opti.lam_g, warm["lam_g"])
    problem.opti.solver("ipopt", opts)
    t0 = time.perf_counter()
    try:
        sol = problem.opti.solve()
        success = True
    except RuntimeError:
        sol = problem.opti.debug
        success = False
    elapsed = time.perf_counter() - t0
    stats = problem.opti.stats()
    problem.stats[stage] = SolveStats(
        status=str(stats.get("return_status")), success=success,
        iterations=int(stats.get("iter_count", -1)), time=elapsed,
        objective=float(sol.value(problem.opti.f)),
    )  # fmt: skip
    if not success:
        raise PlanInfeasible(f"IPOPT: {stats.get('return_status')}", stage=stage)
    problem.last_solution = sol  # type: ignore[attr-defined]
    return KinematicGuide(
        control_points=problem.control_points(sol), segment_times=problem.segment_times,
        regions=problem.regions, phase_of_segment=problem.phase_of_segment,
        stats=dict(problem.stats),
    )  # fmt: skip
