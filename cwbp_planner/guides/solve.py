"""Kinematic guides (paper §IV-A/B): the one entry point `plan_guide`, Stage 1 then Stage 2,
and `check_guide`, the independent checks of a guide against its problem.

Variants are options of `GuideConfig`: ``stage2=False`` is the paper's "w/o Stage 2"
ablation, ``use_knees=False`` the "spline avoid env w/o knee" baseline; knee styles come
with the sequence (``load_sequence(name, knee_style=...)``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cwbp_gym.registry import Sequence, Testbed
from cwbp_planner.collision import PairSet
from cwbp_planner.guides.reachability import reachable_sets
from cwbp_planner.guides.regions import RegionSource, guide_polytopes
from cwbp_planner.guides.schedule import frame_schedules
from cwbp_planner.guides.stage1 import GuideConfig, build_stage1, solve_stage1
from cwbp_planner.guides.stage2 import proxies, solve_stage2, yaw_matrix
from cwbp_planner.guides.types import KinematicGuide, SolveStats

__all__ = ["GuideConfig", "GuideReport", "check_guide", "plan_guide", "proxy_alpha"]


def plan_guide(
    testbed: Testbed, sequence: Sequence, initial_base_xy, cfg: GuideConfig | None = None
) -> KinematicGuide:
    """Stage 1 (and Stage 2 unless ``cfg.stage2`` is False) for ``sequence`` on ``testbed``
    from the base position ``initial_base_xy`` (2,) [m]. ``guide.stats`` holds each stage's
    `SolveStats` (``time``: wall time [s] including building the problem). Raises
    `cwbp_gym.errors.PlanInfeasible` (with ``stage``) when a stage fails."""
    cfg = cfg or GuideConfig()
    t0 = time.perf_counter()
    problem = build_stage1(testbed, sequence, initial_base_xy, cfg)
    build = time.perf_counter() - t0
    try:
        guide = solve_stage1(problem, cfg)
    finally:
        _add_build_time(problem.solutions.get("stage1"), build)
    if cfg.stage2:
        t1 = time.perf_counter()
        try:
            guide = solve_stage2(problem, cfg, testbed.start.yaw)
        finally:
            sol = problem.solutions.get("stage2")
            if sol is not None:
                sol.stats.time = time.perf_counter() - t1
        guide.stats["stage2"].extra["min_alpha_control_points"] = float(
            proxy_alpha(guide, testbed.start.yaw).min()
        )
    guide.stats = {k: s.stats for k, s in problem.solutions.items()}
    return guide


def _add_build_time(sol, build: float) -> None:
    if sol is not None:
        sol.stats.extra["build_time"] = build
        sol.stats.time += build


def proxy_alpha(
    guide: KinematicGuide, yaw: float, samples_per_segment: int | None = None
) -> np.ndarray:
    """α* of every proxy self pair (T, P) at every control-point index (T = S (d + 1)) or,
    with ``samples_per_segment``, at that many times per segment (end points included)."""
    frames = tuple(guide.control_points)
    prox, names = proxies(frames, yaw)
    order = list(prox)
    shapes = [prox[n].shape for n in order]
    pair_idx = [(order.index(a), order.index(b)) for a, b in names]
    R = np.repeat(yaw_matrix(yaw)[None], len(order), axis=0)
    if samples_per_segment is None:
        pts = {f: cp.reshape(-1, 3) for f, cp in guide.control_points.items()}
    else:
        T = guide.segment_times
        t = np.concatenate(
            [np.linspace(T[s], T[s + 1], samples_per_segment) for s in range(len(T) - 1)]
        )
        pts = {f: guide.evaluate(f, t) for f in frames}
    n_t = len(next(iter(pts.values())))
    pos = np.stack([pts[prox[n].frame] + prox[n].offset for n in order], axis=1)  # (T, B, 3)
    # One pair set over all times: body k at time i is index i * B + k.
    B = len(order)
    big = PairSet(shapes * n_t, [(i * B + a, i * B + b) for i in range(n_t) for a, b in pair_idx])
    alpha = big.evaluate(pos.reshape(-1, 3), np.tile(R, (n_t, 1, 1))).alpha
    return alpha.reshape(n_t, len(pair_idx))


@dataclass
class GuideReport:
    """Worst violations of a guide [m] and its proxies' α (see `check_guide`)."""

    region: float  # max over moving control points of the padded-region violation
    reach: float  # max over control points of H (p − p_torso) − h
    contact: float  # max distance of a contact frame's control points from its target
    knee_goal: float  # max distance [m] of a knee from its (soft) knee-style goal
    alpha_control_points: float  # min α over pairs and control points
    alpha_dense: float  # min α over pairs and the dense time sampling


def check_guide(
    testbed: Testbed,
    sequence: Sequence,
    initial_base_xy,
    guide: KinematicGuide,
    samples_per_segment: int = 20,
    regions: RegionSource | None = None,
) -> GuideReport:
    """Check ``guide`` against the constraints of its problem, recomputed independently:
    regions (by the names the guide records, from ``regions``, the source it was planned
    with; default `GuideConfig`'s), reachable sets, contact targets, proxies."""
    frames = tuple(guide.control_points)
    schedules = frame_schedules(testbed, sequence, initial_base_xy, frames)
    source = regions if regions is not None else GuideConfig().regions
    surfaces = {f: schedules[f].surfaces for f in frames}
    all_polys = guide_polytopes(testbed, sequence, initial_base_xy, frames, surfaces, source)
    reach = reachable_sets(testbed.joint_limits or None)
    region = reach_v = contact = knee = 0.0
    ends = np.cumsum([p.duration for p in sequence.phases])
    for f, cp in guide.control_points.items():
        sch = schedules[f]
        polys = {p.name: p for p in all_polys[f]}
        for s, name in enumerate(guide.regions[f]):
            i = int(guide.phase_of_segment[s])
            if name:
                region = max(region, max(polys[name].violation(x) for x in cp[s]))
            if sch.contact[i] is not None:
                contact = max(contact, float(np.abs(cp[s] - sch.contact[i]).max()))
        for i in np.flatnonzero(sch.soft):
            knee = max(knee, float(np.linalg.norm(guide.evaluate(f, ends[i])[0] - sch.goal[i])))
        if f in reach:
            d = cp - guide.control_points["torso"]
            reach_v = max(reach_v, float((d @ reach[f].H.T - reach[f].h).max()))
    yaw = testbed.start.yaw
    return GuideReport(
        region=region,
        reach=reach_v,
        contact=contact,
        knee_goal=knee,
        alpha_control_points=float(proxy_alpha(guide, yaw).min()),
        alpha_dense=float(proxy_alpha(guide, yaw, samples_per_segment).min()),
    )


def stage_times(guide: KinematicGuide) -> dict[str, float]:
    """Wall time [s] per stage of a planned guide."""
    return {k: s.time for k, s in guide.stats.items() if isinstance(s, SolveStats)}
