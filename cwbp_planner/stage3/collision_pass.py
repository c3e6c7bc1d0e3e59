"""Stage 3's collision pass (paper eq. 9): the pairs it constrains and how it is solved.

Pass 2 constrains, per knot, the pairs that come within ``collision_activation`` of their
bound on pass 1's trajectory (dilated by ``collision_window`` knots), hard, and
warm-starts a new CSQP solver from pass 1. When that leaves gaps above
``pass2_retry_gap`` it is solved again as a continuation (bounds moved in
``collision_rounds`` rounds from where pass 1 left each pair); the attempt with the
smaller gaps + violation is kept. An active-set round re-solves it when a pair it did not
constrain ends deep, and pass 1 replaces it when it is both far from consistent and not
collision-free.
"""

from __future__ import annotations

import numpy as np

from cwbp_planner.stage3.collision_residual import pair_distances
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import (
    PassStats,
    StopPlan,
    StopTest,
    build_shooting_problem,
    make_solver,
    pass2_config,
    run_csqp,
    solution,
)
from cwbp_planner.stage3.feasibility import check_plan
from cwbp_planner.stage3.gap_closure import GapClosure
from cwbp_planner.stage3.problem import RobotContext, Stage3Problem, exempt_pairs, release_dt
from cwbp_planner.stage3.rollout import closed_loop_rollout
from cwbp_planner.stage3.tolerances import DEFECT_TOL, PENETRATION_TOL

#: Per knot, {pair id: (signed distance, bound)} [m].
DistanceRows = list[dict[int, tuple[float, float]]]


def collision_candidates(ctx: RobotContext, cfg: Stage3Config) -> list[int]:
    """Geometry pair ids Stage 3 may constrain: self pairs and/or robot-obstacle pairs."""
    candidates: list[int] = []
    if cfg.self_collision:
        candidates += ctx.self_pairs
    if cfg.environment_collision:
        candidates += [pid for pid, _, _ in ctx.env_pairs]
    return candidates


def active_collision_pairs(
    ctx: RobotContext, cfg: Stage3Config, problem: Stage3Problem, ts: np.ndarray, xs: np.ndarray
) -> list[list[int]]:
    """Per knot, the pair ids whose distance is below ``collision_activation``."""
    candidates = collision_candidates(ctx, cfg)
    nq = ctx.model.nq
    active, exempt = [], [exempt_pairs(ctx, problem.phases, t, release_dt(cfg)) for t in ts]
    for x, skip in zip(xs, exempt, strict=True):
        ids = [p for p in candidates if p not in skip]
        d = pair_distances(ctx, x[:nq], ids)
        active.append([p for p, di in zip(ids, d, strict=True) if di < cfg.collision_activation])
    w = cfg.collision_window
    if w > 0:  # dilate in time; exempt pairs stay out of contact knots
        active = [
            sorted(
                p
                for p in {p for a in active[max(0, k - w) : k + w + 1] for p in a}
                if p not in skip
            )
            for k, skip in enumerate(exempt)
        ]
    return active


def union_pairs(a: list[list[int]], b: list[list[int]]) -> list[list[int]]:
    """Per knot, the sorted union of two per-knot lists of pair ids."""
    return [sorted(set(x) | set(y)) for x, y in zip(a, b, strict=True)]


def deepest(rows: DistanceRows) -> float:
    """How far [m] the deepest pair of `effective_distances` rows is below its bound."""
    return max((b - d for row in rows for d, b in row.values()), default=0.0)


def effective_distances(ctx, cfg, xs, active) -> DistanceRows:
    """Per knot, {pair: (distance, bound)} [m] of the active pairs: where each starts and
    the bound it must reach (the margin)."""
    nq = ctx.model.nq
    out = []
    for x, ids in zip(xs, active, strict=True):
        d = pair_distances(ctx, x[:nq], list(ids)) if ids else []
        out.append({p: (float(di), cfg.collision_margin) for p, di in zip(ids, d, strict=True)})
    return out


def pairs_near(ctx, cfg, problem, ts, xs, active) -> tuple[list[list[int]], DistanceRows]:
    """Per knot, the union of pairs ``active`` and those within ``collision_activation``
    of trajectory ``xs``, and their `effective_distances` rows along ``xs``."""
    xs = np.asarray(xs)
    union = union_pairs(active, active_collision_pairs(ctx, cfg, problem, ts, xs))
    return union, effective_distances(ctx, cfg, xs, union)


def feasible_test(ctx: RobotContext, cfg: Stage3Config, problem, ts) -> StopTest | None:
    """The independent feasibility check as a CSQP stop test (None when
    ``feasibility_check_every`` is 0): it returns the solver's iterate when the check
    accepts it, else the iterate's gap closure (`gap_closure`, no gaps, joints inside
    their limits) when ``closure_gap`` allows one and the check accepts that, else its
    closed-loop rollout (`rollout`, no gaps) when ``rollout_gap`` allows one and the check
    accepts that, else None."""
    if cfg.feasibility_check_every <= 0:
        return None
    gate = cfg.feasibility_gap_gate * DEFECT_TOL
    closure: list[GapClosure] = []  # built at its first use: ~0.2 s of knot models

    def accepted(xs, us) -> bool:
        return check_plan(
            ctx, problem, ts, np.asarray(xs), np.asarray(us), gains=cfg.contact_gains, dt=cfg.dt
        ).feasible

    def feasible(solver):
        # The check recomputes the solver's own gaps: skip it while they are far above
        # the accepted defect (it costs ~1 s on a 15 s plan); the closure and the rollout
        # start only within their own gaps, past which they move the plan too far.
        gap = max(float(np.abs(f).max()) for f in solver.fs)
        alone = cfg.rollout_gap <= 0 and cfg.closure_gap <= 0
        if gap <= (gate if alone else DEFECT_TOL) and accepted(solver.xs, solver.us):
            return StopPlan(*solution(solver))
        if gap <= cfg.closure_gap:
            if not closure:
                closure.append(GapClosure(ctx, cfg, problem, ts))
            xs, us, _ = closure[0](solver.xs, solver.us)
            if accepted(xs, us):
                return StopPlan(list(xs), list(us), closed=True)
        if gap <= cfg.rollout_gap:
            shooting = solver.problem
            try:
                xs, us = closed_loop_rollout(
                    ctx, shooting.runningModels, shooting.x0, solver.xs, solver.us, solver.K
                )
            except FloatingPointError:
                return None
            if accepted(xs, us):
                return StopPlan(list(xs), list(us), rollout=True)
        return None

    return feasible


def collision_pass(ctx, cfg, cfg2, problem, ts, xs, us, active, rounds: int, stats: PassStats):
    """Pass 2 from ``(xs, us)`` in ``rounds`` continuation rounds (1 = bounds at once):
    in round r of R the bound of a pair that starts at d < bound is d + r/R (bound − d),
    ``collision_round_iters`` CSQP iterations per early round and ``max_iter_pass2`` in the
    last, which stops at the first plan the independent check accepts. Returns the
    solution; ``stats`` sums the rounds. Each round's problem and solver are dropped
    before the next is built (a 375-knot problem with its solver holds ~1 GB)."""
    stop = feasible_test(ctx, cfg, problem, ts)
    start = effective_distances(ctx, cfg, np.asarray(xs), active) if rounds > 1 else []
    for r in range(1, rounds + 1):
        lower = None
        if r < rounds:
            lower = [
                {p: d + r / rounds * (b - d) for p, (d, b) in row.items() if d < b} for row in start
            ]
        shooting = build_shooting_problem(ctx, cfg2, problem, ts, active, lower_per_knot=lower)
        solver = make_solver(shooting, cfg2)
        iters = cfg.max_iter_pass2 if r == rounds else cfg.collision_round_iters
        done, spent = stats.iterations, stats.solve_time
        last = r == rounds
        xs, us = run_csqp(
            solver, xs, us, iters, stats, cfg2, early_stop=last, stop=stop if last else None
        )
        stats.iterations += done
        stats.solve_time += spent
        shooting = solver = None
    return xs, us


def active_set_round(ctx, cfg, cfg2, problem, ts, start, st, xs, active, rounds, passes, r):
    """Pass 2 constrains the pairs near pass 1's trajectory only; a limb it moves can end
    in a pair it was not told about (hole_step_over from (0.011, 0.023): the right foot
    12.8 cm into the wall at three knots, every constrained pair satisfied). When an
    unconstrained pair of the kept pass-2 plan (``st``, ``xs``) is deeper than its bound
    by more than the accepted penetration, pass 2 runs again from pass 1 (``start``)
    with the pairs near either trajectory ("pass2_active_set", "pass2_active_set2",
    ...; ``rounds`` continuation rounds as the kept pass 2). Returns (stats, xs, us,
    active) of the new pass when the independent check accepted it, or when its
    deepest pair (of the union) is shallower than the kept one's and its gaps within
    ``active_set_gap_ratio`` of them; else None."""
    union, kept_rows = pairs_near(ctx, cfg, problem, ts, xs, active)
    missed = [
        {p: db for p, db in row.items() if p not in constrained}
        for row, constrained in zip(kept_rows, map(set, active), strict=True)
    ]
    if deepest(missed) <= PENETRATION_TOL:
        return None
    name = "pass2_active_set" + ("" if r == 1 else str(r))
    st2 = passes.setdefault(name, PassStats(collision_constraints=sum(len(u) for u in union)))
    xs2, us2 = collision_pass(ctx, cfg, cfg2, problem, ts, start[0], start[1], union, rounds, st2)
    # CSQP's norms sum over knots; the depths are per pair: compare the deepest pair of
    # the union in both plans, and keep the gaps bounded.
    new_rows = effective_distances(ctx, cfg, np.asarray(xs2), union)
    bounded = st2.gap_norm <= max(cfg.active_set_gap_ratio * st.gap_norm, cfg.pass2_retry_gap)
    if st2.stopped_feasible or (deepest(new_rows) < deepest(kept_rows) and bounded):
        st.rejected = True
        return st2, xs2, us2, union
    st2.rejected = True
    return None


def falls_back_to_pass1(ctx, cfg, problem, ts, st: PassStats, gap1: float, xs, active) -> bool:
    """Whether the pass-1 plan replaces the kept pass-2 plan (``st``, ``xs``, pairs
    ``active``): when CSQP left pass 2 far from dynamically consistent (gaps above
    ``max(fallback_gap_ratio gap1, fallback_gap_floor)``, the collision constraints
    fighting the guides; never when the independent check accepted it) *and* it is not
    collision-free (a pair, of those it constrained
    or those near its own trajectory, deeper than the accepted penetration below its
    bound). A collision-free pass 2 is kept however large its gaps: the polish closes
    gaps, not penetrations (hole_step_on from (0.036, -0.047): pass 2 ended
    collision-free with gaps 9.9; replaced by pass 1, 14.7 cm deep, 100 polish iterations
    did not pull it out; polished from pass 2 it reached defect 1.5e-3)."""
    if st.stopped_feasible or st.gap_norm <= max(
        cfg.fallback_gap_ratio * gap1, cfg.fallback_gap_floor
    ):
        return False
    return deepest(pairs_near(ctx, cfg, problem, ts, xs, active)[1]) > PENETRATION_TOL


def solve_pass2(ctx, cfg: Stage3Config, problem, ts, xs1, us1, passes: dict[str, PassStats]):
    """The collision pass from pass 1's ``(xs1, us1)``: one linearised pull-out, then (if
    CSQP ends far from consistent) the continuation (``pass2_pull_out`` False: the
    continuation alone); the attempt with the smaller gaps + violation is kept, the other
    marked rejected; then the active-set rounds and the fallback to pass 1. Returns
    ``(xs, us)``, or None when no pair is near."""
    active = active_collision_pairs(ctx, cfg, problem, ts, np.asarray(xs1))
    n_active = sum(len(a) for a in active)
    if not n_active:
        return None
    cfg2 = pass2_config(cfg)
    gap1 = passes["pass1"].gap_norm if "pass1" in passes else np.inf
    tried = []
    attempts = [("pass2", 1), ("pass2_continuation", cfg.collision_rounds)]
    if not cfg.pass2_pull_out and cfg.collision_rounds > 1:
        attempts = attempts[1:]
    for name, rounds in attempts:
        if tried and (rounds <= 1 or _consistent(tried[-1][1], cfg.pass2_retry_gap)):
            break
        st = passes.setdefault(name, PassStats(collision_constraints=n_active))
        xs_a, us_a = collision_pass(ctx, cfg, cfg2, problem, ts, xs1, us1, active, rounds, st)
        tried.append((st.gap_norm + st.constraint_norm, st, xs_a, us_a))
    # A plan the independent check accepted is kept; else the smaller gaps + violation.
    best = min(tried, key=lambda a: (not a[1].stopped_feasible, a[0]))
    _, st, xs, us = best
    for other in tried:
        other[1].rejected = other is not best
    rounds = 1 if best[1] is passes.get("pass2") else cfg.collision_rounds
    for r in range(1, cfg.active_set_rounds + 1):
        better = active_set_round(
            ctx, cfg, cfg2, problem, ts, (xs1, us1), st, xs, active, rounds, passes, r
        )
        if better is None:
            break
        st, xs, us, active = better
    if falls_back_to_pass1(ctx, cfg, problem, ts, st, gap1, xs, active):
        st.rejected = True
        xs, us = xs1, us1
    return xs, us


def _consistent(stats: PassStats, tol: float) -> bool:
    """Whether a pass needs no retry: the independent check accepted its plan, or its
    gaps and constraint violation are within ``tol``."""
    return stats.stopped_feasible or (stats.gap_norm <= tol and stats.constraint_norm <= tol)
