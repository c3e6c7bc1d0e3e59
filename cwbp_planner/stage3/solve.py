"""Stage 3 solve: ``mim_solvers.SolverCSQP`` in two passes (paper §IV-D).

Pass 1 tracks the guides under dynamics, limits and (barrier or hard) friction, without
collision constraints. Pass 2 rebuilds the problem with the signed-distance constraints
of every pair that comes within ``collision_activation`` of contact at a knot of the
pass-1 solution, and warm-starts a new solver from pass 1.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field

import crocoddyl
import mim_solvers
import numpy as np

from cwbp_planner.stage3.collision_residual import signed_distances
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.problem import RobotContext, Stage3Problem, knot_model, pair_allowances
from cwbp_planner.stage3.seed import balanced_controls
from cwbp_planner.threads import solver_threads
from cwbp_planner.tolerances import PENETRATION_TOL

log = logging.getLogger(__name__)


@dataclass
class PassStats:
    iterations: int = 0
    converged: bool = False
    solve_time: float = 0.0  # [s]
    kkt: float = float("nan")
    constraint_norm: float = float("nan")
    gap_norm: float = float("nan")  # dynamics gaps left by the multiple-shooting solve
    rejected: bool = False  # its plan was not kept (another attempt, or pass 1, was)
    collision_constraints: int = 0


@dataclass
class Stage3Result:
    """A Stage-3 trajectory: knots (N + 1), controls (N), contact forces per frame."""

    t: np.ndarray  # (N + 1,) [s]
    xs: np.ndarray  # (N + 1, nq + nv) Pinocchio state
    us: np.ndarray  # (N, nu) [N m]
    forces: dict[str, np.ndarray]  # frame -> (N, 6) world-aligned wrench [N, N m] (0 if free)
    phase_index: np.ndarray  # (N + 1,) int
    passes: dict[str, PassStats] = field(default_factory=dict)


def pair_distances(ctx: RobotContext, q: np.ndarray, pair_ids: list[int]) -> np.ndarray:
    """Signed distances [m] (len(pair_ids),) of geometry pairs at configuration ``q``."""
    return signed_distances(ctx.model, ctx.model.createData(), ctx.geometry, q, pair_ids)


def collision_candidates(ctx: RobotContext, cfg: Stage3Config) -> list[int]:
    """Geometry pair ids Stage 3 may constrain: self pairs and/or robot-obstacle pairs."""
    candidates: list[int] = []
    if cfg.self_collision:
        candidates += ctx.self_pairs
    if cfg.environment_collision:
        candidates += [pid for pid, _, _ in ctx.env_pairs]
    return candidates


def _solver(problem: crocoddyl.ShootingProblem, cfg: Stage3Config) -> mim_solvers.SolverCSQP:
    solver = mim_solvers.SolverCSQP(problem)
    solver.termination_tolerance = cfg.termination_tolerance
    solver.max_qp_iters = cfg.max_qp_iters
    solver.eps_abs, solver.eps_rel = cfg.eps_abs, cfg.eps_rel
    solver.use_filter_line_search = cfg.line_search == "filter"
    solver.with_callbacks = False
    return solver


def _run(
    solver, xs, us, max_iter: int, stats: PassStats, cfg: Stage3Config, early_stop: bool = True
):
    """``max_iter`` CSQP iterations from ``(xs, us)`` within ``cfg.max_solve_time``; with
    ``early_stop`` and ``cfg.early_stop_every`` > 0, in chunks of that many, stopping once
    the gaps and constraint violation are below ``cfg.early_stop_gap`` and the cost
    changed by less than ``cfg.early_stop_cost_rtol`` over the last chunk (CSQP's KKT test
    rarely fires on these problems: converged plans spent 30 of their 60 iterations on
    1e-5 cost changes)."""
    chunk = cfg.early_stop_every if early_stop else 0
    t0 = time.perf_counter()
    done, previous, converged = 0, None, False
    while done < max_iter:
        n = max_iter - done if chunk <= 0 else min(chunk, max_iter - done)
        left = cfg.max_solve_time - (time.perf_counter() - t0)
        if left <= 0.0:
            log.warning("CSQP: stopped at the %.0f s cap", cfg.max_solve_time)
            break
        solver.max_solve_time = left
        converged = bool(solver.solve(list(xs), list(us), n, False))
        done += int(solver.iter)
        if converged or chunk <= 0:
            break
        # A call that accepted no step is called again from the same point: the QP's
        # ADMM duals and rho carry over, so each call runs ``max_qp_iters`` more ADMM
        # iterations on the same QP until its step passes the line search (the tilted
        # stairs from (-0.046, -0.019): polished feasible in 60 iterations after such
        # retries, 0 iterations and infeasible when stopped at the first); one that never
        # passes spins until the time cap (the stairs from (-0.020, -0.003): 60 calls of
        # ~3-4 s in the 240 s).
        xs, us = solver.xs, solver.us
        cost = float(solver.cost)
        consistent = max(solver.gap_norm, solver.constraint_norm) <= cfg.early_stop_gap
        if consistent and previous is not None:
            if abs(previous - cost) <= cfg.early_stop_cost_rtol * max(abs(cost), 1e-12):
                break
        previous = cost
    stats.converged = converged
    stats.solve_time = time.perf_counter() - t0
    stats.iterations = done
    stats.kkt, stats.constraint_norm = float(solver.KKT), float(solver.constraint_norm)
    stats.gap_norm = float(solver.gap_norm)
    log.info(
        "CSQP: %d iterations in %.1f s, converged %s, KKT %.2e, constraints %.2e, gaps %.2e",
        stats.iterations,
        stats.solve_time,
        stats.converged,
        stats.kkt,
        stats.constraint_norm,
        stats.gap_norm,
    )


def active_collision_pairs(
    ctx: RobotContext, cfg: Stage3Config, problem: Stage3Problem, ts: np.ndarray, xs: np.ndarray
) -> list[list[int]]:
    """Per knot, the pair ids whose distance is below ``collision_activation``."""
    candidates = collision_candidates(ctx, cfg)
    nq = ctx.model.nq
    active, allows = [], [pair_allowances(ctx, problem.phases, t) for t in ts]
    for x, allow in zip(xs, allows, strict=True):
        ids = [p for p in candidates if allow.get(p, 0.0) < np.inf]
        d = pair_distances(ctx, x[:nq], ids) + np.array([allow.get(p, 0.0) for p in ids])
        active.append([p for p, di in zip(ids, d, strict=True) if di < cfg.collision_activation])
    w = cfg.collision_window
    if w > 0:  # dilate in time; exempt pairs stay out of contact knots
        active = [
            sorted(
                p
                for p in {p for a in active[max(0, k - w) : k + w + 1] for p in a}
                if allow.get(p, 0.0) < np.inf
            )
            for k, allow in enumerate(allows)
        ]
    return active


def _consistent(stats: PassStats, tol: float) -> bool:
    return stats.gap_norm <= tol and stats.constraint_norm <= tol


def _collision_pass(ctx, cfg, cfg2, problem, ts, xs, us, active, rounds: int, stats: PassStats):
    """Pass 2 from ``(xs, us)`` in ``rounds`` continuation rounds (1 = bounds at once).
    Returns the solution and its shooting problem; ``stats`` sums the rounds."""
    start = (
        _effective_distances(ctx, cfg, problem, ts, np.asarray(xs), active) if rounds > 1 else []
    )
    for r in range(1, rounds + 1):
        lower = None
        if r < rounds:
            lower = [
                {p: d + r / rounds * (b - d) for p, (d, b) in row.items() if d < b} for row in start
            ]
        shooting = build_shooting_problem(ctx, cfg2, problem, ts, active, lower_per_knot=lower)
        solver = _solver(shooting, cfg2)
        iters = cfg.max_iter_pass2 if r == rounds else cfg.collision_round_iters
        done, spent = stats.iterations, stats.solve_time
        _run(solver, xs, us, iters, stats, cfg, early_stop=r == rounds)
        stats.iterations += done
        stats.solve_time += spent
        xs, us = [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]
    return xs, us, shooting


def _active_set_round(ctx, cfg, cfg2, problem, ts, start, st, xs, active, rounds, passes, r):
    """Pass 2 constrains the pairs near pass 1's trajectory only; a limb it moves can end
    in a pair it was not told about (hole_step_over from (0.011, 0.023): the right foot
    12.8 cm into the wall at three knots, every constrained pair satisfied). When an
    unconstrained pair of the kept pass-2 plan (``st``, ``xs``) is deeper than its bound
    by more than the accepted penetration, pass 2 runs again from pass 1 (``start``)
    with the pairs near either trajectory ("pass2_active_set", "pass2_active_set2",
    ...; ``rounds`` continuation rounds as the kept pass 2). Returns (stats, xs, us,
    shooting, active) of the new pass when its deepest pair (of the union) is shallower
    than the kept one's and its gaps within 10x of them, else None."""
    union, kept_rows = _pairs_near(ctx, cfg, problem, ts, xs, active)
    missed = [
        {p: db for p, db in row.items() if p not in constrained}
        for row, constrained in zip(kept_rows, map(set, active), strict=True)
    ]
    if _deepest(missed) <= PENETRATION_TOL:
        return None
    name = "pass2_active_set" + ("" if r == 1 else str(r))
    st2 = passes.setdefault(name, PassStats(collision_constraints=sum(len(u) for u in union)))
    xs2, us2, shooting2 = _collision_pass(
        ctx, cfg, cfg2, problem, ts, start[0], start[1], union, rounds, st2
    )
    # CSQP's norms sum over knots; the depths are per pair: compare the deepest pair of
    # the union in both plans, and keep the gaps within 10x (or the retry threshold).
    new_rows = _effective_distances(ctx, cfg, problem, ts, np.asarray(xs2), union)
    if _deepest(new_rows) < _deepest(kept_rows) and st2.gap_norm <= max(
        10.0 * st.gap_norm, cfg.pass2_retry_gap
    ):
        st.rejected = True
        return st2, xs2, us2, shooting2, union
    st2.rejected = True
    return None


def _falls_back_to_pass1(ctx, cfg, problem, ts, st: PassStats, gap1: float, xs, active) -> bool:
    """Whether the pass-1 plan replaces the kept pass-2 plan (``st``, ``xs``, pairs
    ``active``): when CSQP left pass 2 far from dynamically consistent (gaps above
    ``max(100 gap1, 1)``, the collision constraints fighting the guides) *and* it is not
    collision-free (a pair, of those it constrained or those near its own trajectory,
    deeper than the accepted penetration below its bound). A collision-free pass 2 is
    kept however large its gaps: the pipeline's polish closes gaps, not penetrations
    (hole_step_on from (0.036, -0.047): pass 2 ended collision-free with gaps 9.9 and was
    replaced by pass 1, 14.7 cm deep, which 100 polish iterations did not pull out;
    polished from pass 2 it reached defect 1.5e-3)."""
    if st.gap_norm <= max(100.0 * gap1, 1.0):
        return False
    return _deepest(_pairs_near(ctx, cfg, problem, ts, xs, active)[1]) > PENETRATION_TOL


def _pairs_near(ctx, cfg, problem, ts, xs, active) -> tuple[list[list[int]], list[dict]]:
    """Per knot, the union of pairs ``active`` and those within ``collision_activation``
    of trajectory ``xs``, and their `_effective_distances` rows along ``xs``."""
    xs = np.asarray(xs)
    union = union_pairs(active, active_collision_pairs(ctx, cfg, problem, ts, xs))
    return union, _effective_distances(ctx, cfg, problem, ts, xs, union)


def union_pairs(a: list[list[int]], b: list[list[int]]) -> list[list[int]]:
    """Per knot, the sorted union of two per-knot lists of pair ids."""
    return [sorted(set(x) | set(y)) for x, y in zip(a, b, strict=True)]


def _deepest(rows: list[dict[int, tuple]]) -> float:
    """How far [m] the deepest pair of `_effective_distances` rows is below its bound."""
    return max((b - d for row in rows for d, b in row.values()), default=0.0)


def _effective_distances(ctx, cfg, problem, ts, xs, active) -> list[dict[int, tuple]]:
    """Per knot, {pair: (distance, bound)} [m] of the active pairs: where each starts and
    the bound it must reach (the margin less its contact allowance)."""
    nq = ctx.model.nq
    out = []
    for t, x, ids in zip(ts, xs, active, strict=True):
        allow = pair_allowances(ctx, problem.phases, t)
        d = pair_distances(ctx, x[:nq], list(ids)) if ids else []
        out.append(
            {
                p: (float(di), cfg.collision_margin - allow.get(p, 0.0))
                for p, di in zip(ids, d, strict=True)
            }
        )
    return out


def build_shooting_problem(
    ctx, cfg, problem, ts, pairs_per_knot=None, penalty: float = 0.0, lower_per_knot=None
):
    pairs_per_knot = pairs_per_knot or [[] for _ in ts]
    lower_per_knot = lower_per_knot or [None for _ in ts]
    models = [
        knot_model(
            ctx,
            cfg,
            problem,
            t,
            terminal=k == len(ts) - 1,
            collision_pairs=pairs_per_knot[k],
            collision_penalty=penalty,
            collision_lower=lower_per_knot[k],
        )
        for k, t in enumerate(ts)
    ]
    running, terminal = models[:-1], models[-1]
    shooting = crocoddyl.ShootingProblem(np.asarray(problem.x0), running, terminal)
    threads = solver_threads()
    if not any(pairs_per_knot) and shooting.nthreads != threads:
        # With Python collision residuals crocoddyl runs one thread (and warns when set).
        shooting.nthreads = threads
    return shooting


def _forces(ctx, shooting, xs, us, frames) -> dict[str, np.ndarray]:
    out = {f: np.zeros((len(us), 6)) for f in frames}
    for k, m in enumerate(shooting.runningModels):
        d = m.createData()
        m.calc(d, xs[k], us[k])
        for name, cd in d.differential.multibody.contacts.contacts.todict().items():
            out[name][k] = cd.f.vector
    return out


def _pass2_config(cfg: Stage3Config) -> Stage3Config:
    """Pass-2 weights and QP budget: the collision pass and the polish use them."""
    return dataclasses.replace(
        cfg,
        w_friction_barrier=cfg.w_friction_barrier_pass2,
        max_qp_iters=cfg.max_qp_iters_pass2,
        w_goal=cfg.w_goal_pass2,
    )


def polish_stage3(
    problem: Stage3Problem,
    cfg: Stage3Config,
    ctx: RobotContext,
    result: Stage3Result,
    *,
    also: list[list[int]] | None = None,
) -> Stage3Result:
    """Up to ``cfg.polish_iters`` more CSQP iterations from ``result``: pass-2 costs, the
    collision pairs within ``collision_activation`` of ``result``'s own trajectory hard
    (bounds below), QPs of ``polish_max_qp_iters`` ADMM iterations at ``polish_eps_abs``
    and the merit line search. ``also``: per knot, more pair ids to constrain (those an
    earlier polish ran into). The returned result carries ``result``'s passes and a
    "polish" pass; whether it is better is the caller's (independent) check."""
    ts = result.t
    xs, us = [np.array(x) for x in result.xs], [np.array(u) for u in result.us]
    collisions = cfg.self_collision or cfg.environment_collision
    active = active_collision_pairs(ctx, cfg, problem, ts, result.xs) if collisions else None
    if active and also:
        active = union_pairs(active, also)
    lower = None
    if active:
        # A pair may not get closer than it is, nor stay deeper than the accepted
        # penetration less the margin; the polish is for gaps and limits, not clearance.
        lower = [
            {p: min(b, max(d, b - PENETRATION_TOL)) for p, (d, b) in row.items()}
            for row in _effective_distances(ctx, cfg, problem, ts, result.xs, active)
        ]
    cfgp = dataclasses.replace(
        _pass2_config(cfg),
        max_qp_iters=cfg.polish_max_qp_iters,
        eps_abs=cfg.polish_eps_abs,
        line_search="merit",
        early_stop_every=10,
    )
    shooting = build_shooting_problem(ctx, cfgp, problem, ts, active, lower_per_knot=lower)
    solver = _solver(shooting, cfgp)
    n_active = sum(len(a) for a in active) if active else 0
    stats = PassStats(collision_constraints=n_active)
    _run(solver, xs, us, cfg.polish_iters, stats, cfgp)
    xs, us = [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]
    return dataclasses.replace(
        result,
        xs=np.asarray(xs),
        us=np.asarray(us),
        forces=_forces(ctx, shooting, xs, us, sorted(result.forces)),
        passes={**result.passes, "polish": stats},
    )


def solve_stage3(
    problem: Stage3Problem,
    cfg: Stage3Config,
    ctx: RobotContext | None = None,
    *,
    pass1: tuple[list[np.ndarray], list[np.ndarray]] | None = None,
) -> Stage3Result:
    """Solve Stage 3 for ``problem`` (the seed: IK reference states and the balanced
    torques). ``pass1``: a pass-1 solution ``(xs, us)`` to start pass 2 from instead of
    solving pass 1 again."""
    ctx = ctx or RobotContext.build(problem.obstacles)
    ts = problem.knot_times(cfg.dt)
    xs0 = [np.asarray(problem.state_reference(t), dtype=float) for t in ts]
    xs0[0] = np.asarray(problem.x0, dtype=float)
    shooting = build_shooting_problem(ctx, cfg, problem, ts)
    if cfg.seed == "balanced":
        us0, _ = balanced_controls(
            ctx, problem, ts, xs0, cfg.dt, friction_facets=cfg.friction_facets
        )
    else:
        us0 = shooting.quasiStatic(xs0[:-1])
    passes: dict[str, PassStats] = {}

    xs, us = xs0, us0
    if pass1 is not None:
        xs, us = [np.array(x) for x in pass1[0]], [np.array(u) for u in pass1[1]]
    elif cfg.dynamic_pass:
        stats = passes.setdefault("pass1", PassStats())
        solver = _solver(shooting, cfg)
        _run(solver, xs, us, cfg.max_iter_pass1, stats, cfg)
        xs, us = [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]

    if cfg.self_collision or cfg.environment_collision:
        active = active_collision_pairs(ctx, cfg, problem, ts, np.asarray(xs))
        n_active = sum(len(a) for a in active)
        if n_active:
            cfg2 = _pass2_config(cfg)
            if cfg.collision_penalty_iters > 0:
                soft = passes.setdefault("pass2_soft", PassStats(collision_constraints=n_active))
                shooting = build_shooting_problem(
                    ctx, cfg2, problem, ts, active, penalty=cfg.w_collision_penalty
                )
                solver = _solver(shooting, cfg2)
                _run(solver, xs, us, cfg.collision_penalty_iters, soft, cfg2, early_stop=False)
                xs, us = [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]
            gap1 = passes["pass1"].gap_norm if "pass1" in passes else np.inf
            xs1, us1 = xs, us
            # One linearised pull-out first; if CSQP ends far from consistent, again from
            # pass 1 as a continuation (each solves plans the other loses). The attempt
            # with the smaller gaps + constraint violation is kept, the other is marked
            # rejected.
            tried = []
            for name, rounds in (("pass2", 1), ("pass2_continuation", cfg.collision_rounds)):
                if tried and (rounds <= 1 or _consistent(tried[-1][1], cfg.pass2_retry_gap)):
                    break
                st = passes.setdefault(name, PassStats(collision_constraints=n_active))
                xs_a, us_a, shooting_a = _collision_pass(
                    ctx, cfg, cfg2, problem, ts, xs1, us1, active, rounds, st
                )
                tried.append((st.gap_norm + st.constraint_norm, st, xs_a, us_a, shooting_a))
            best = min(tried, key=lambda a: a[0])
            _, st, xs, us, shooting = best
            for other in tried:
                other[1].rejected = other is not best
            rounds = 1 if best is tried[0] else cfg.collision_rounds
            for r in range(1, cfg.active_set_rounds + 1):
                better = _active_set_round(
                    ctx, cfg, cfg2, problem, ts, (xs1, us1), st, xs, active, rounds, passes, r
                )
                if better is None:
                    break
                st, xs, us, shooting, active = better
            if _falls_back_to_pass1(ctx, cfg, problem, ts, st, gap1, xs, active):
                st.rejected = True
                xs, us = xs1, us1

    frames = sorted({c.frame for p in problem.phases for c in p.contacts})
    return Stage3Result(
        t=ts,
        xs=np.asarray(xs),
        us=np.asarray(us),
        forces=_forces(ctx, shooting, xs, us, frames),
        phase_index=np.array([problem.phase_at(t) for t in ts]),
        passes=passes,
    )
