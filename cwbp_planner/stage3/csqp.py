"""CSQP plumbing shared by the Stage-3 passes and the polish: the shooting problem of a
knot grid, the solver with a config's settings, a budgeted run with the early stop, the
contact forces of a solution, and the per-pass statistics."""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import crocoddyl
import mim_solvers
import numpy as np

from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.problem import RobotContext, Stage3Problem, knot_model
from cwbp_planner.threads import solver_threads

log = logging.getLogger(__name__)


@dataclass
class PassStats:
    """What one CSQP pass did (iterations, time [s], final norms)."""

    iterations: int = 0
    converged: bool = False
    solve_time: float = 0.0  # [s]
    kkt: float = float("nan")
    constraint_norm: float = float("nan")
    gap_norm: float = float("nan")  # dynamics gaps left by the multiple-shooting solve
    rejected: bool = False  # its plan was not kept (pass 1, or another pass, was)
    collision_constraints: int = 0
    stopped_feasible: bool = False  # ended by the independent feasibility check
    rolled_out: bool = False  # its plan is the closed-loop rollout of an iterate (no gaps)
    closed: bool = False  # its plan is the gap closure of an iterate (`gap_closure`)
    diverged: bool = False  # ended when its cost ran away (``diverge_ratio``)
    idle_calls: int = 0  # chunked solve calls that accepted no step
    idle_time: float = 0.0  # [s] spent in them
    calls: list[int] = field(default_factory=list)  # steps each solve call accepted


@dataclass
class Stage3Result:
    """A Stage-3 trajectory: knots (N + 1), controls (N), contact forces per frame."""

    t: np.ndarray  # (N + 1,) [s]
    xs: np.ndarray  # (N + 1, nq + nv) Pinocchio state
    us: np.ndarray  # (N, nu) [N m]
    forces: dict[str, np.ndarray]  # frame -> (N, 6) world-aligned wrench [N, N m] (0 if free)
    phase_index: np.ndarray  # (N + 1,) int
    passes: dict[str, PassStats] = field(default_factory=dict)


def make_solver(problem: crocoddyl.ShootingProblem, cfg: Stage3Config) -> mim_solvers.SolverCSQP:
    """A CSQP solver with ``cfg``'s tolerances, QP budget and line search."""
    solver = mim_solvers.SolverCSQP(problem)
    solver.termination_tolerance = cfg.termination_tolerance
    solver.max_qp_iters = cfg.max_qp_iters
    solver.rho_update_interval = cfg.rho_update_interval
    solver.equality_qp_initial_guess = cfg.equality_qp_initial_guess
    solver.eps_abs, solver.eps_rel = cfg.eps_abs, cfg.eps_rel
    if cfg.step_control == "levenberg-marquardt":
        solver.use_filter_line_search = False
        solver.mu_dynamic = solver.mu_constraint = cfg.lm_mu
    else:
        solver.use_filter_line_search = cfg.line_search == "filter"
    solver.filter_size = cfg.filter_size
    solver.adaptive_rho_tolerance = cfg.adaptive_rho_tolerance
    solver.with_callbacks = False
    return solver


class StopPlan(NamedTuple):
    """The feasible plan a stop test found: the solver's iterate, its gap closure
    (``closed``) or its closed-loop rollout (``rollout``)."""

    xs: list[np.ndarray]
    us: list[np.ndarray]
    rollout: bool = False
    closed: bool = False


#: A stop test on the solver's current iterate: a `StopPlan` ends the run; None goes on.
StopTest = Callable[[object], "StopPlan | None"]


class _StopCallback(mim_solvers.CallbackAbstract):
    """Runs ``stop`` on the solver's iterate every ``every`` iterations; when it returns a
    plan, keeps it and ends the solve after this iteration (by exhausting its time
    budget: CSQP checks it each iteration), so the iterates are those of an uninterrupted
    run. Chunked ``solve`` calls are not: each call starts its QP from a fresh
    equality-QP guess."""

    def __init__(self, stop: StopTest, every: int):
        mim_solvers.CallbackAbstract.__init__(self)
        self.stop, self.every, self.fired, self.done = stop, every, False, 0

    def __call__(self, solver, *args) -> None:
        self.done += 1
        if self.done % self.every == 0:
            found = self.stop(solver)
            if found is not None:
                # The plan that passed; the solver may take one more step before it stops.
                self.fired, self.solution = True, found
                solver.max_solve_time = 1e-12


class _DivergenceCallback(mim_solvers.CallbackAbstract):
    """Ends the solve once the cost exceeds ``ratio`` times the first iterate's (the
    filter line search can accept full steps that raise cost and gaps together, and then
    does not come back)."""

    def __init__(self, ratio: float):
        mim_solvers.CallbackAbstract.__init__(self)
        self.ratio, self.first, self.diverged = ratio, None, False

    def __call__(self, solver, *args) -> None:
        cost = float(solver.cost)
        if self.first is None:
            self.first = cost
        elif not np.isfinite(cost) or cost > self.ratio * max(self.first, 1e-12):
            self.diverged = True
            solver.max_solve_time = 1e-12


def run_csqp(
    solver,
    xs,
    us,
    max_iter: int,
    stats: PassStats,
    cfg: Stage3Config,
    early_stop: bool = True,
    stop: StopTest | None = None,
    diverge_ratio: float = 0.0,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``max_iter`` CSQP iterations from ``(xs, us)`` within ``cfg.max_solve_time`` [s];
    with ``early_stop`` and ``cfg.early_stop_every`` > 0, in chunks of that many, stopping
    once the gaps and constraint violation are below ``cfg.early_stop_gap`` and the cost
    changed by less than ``cfg.early_stop_cost_rtol`` over the last chunk (CSQP's KKT test
    rarely fires on these problems: converged plans spent 30 of their 60 iterations on
    1e-5 cost changes); with ``stop``, also every ``cfg.feasibility_check_every``
    iterations (a solver callback) and once on the last iterate, stopping when it returns
    a plan; with ``diverge_ratio`` > 0, it ends (``stats.diverged``) once the cost exceeds
    that multiple of the first iterate's. Under ``cfg.step_control``
    "levenberg-marquardt" each call runs one iteration (`_LevenbergMarquardt`). Fills
    ``stats`` and returns the solution (copies): the plan the stop test accepted, else
    the solver's last iterate."""
    chunk = cfg.early_stop_every if early_stop else 0
    lm = _LevenbergMarquardt(cfg) if cfg.step_control == "levenberg-marquardt" else None
    callback, callbacks = None, []
    if stop is not None and cfg.feasibility_check_every > 0:
        callback = _StopCallback(stop, cfg.feasibility_check_every)
        callbacks.append(callback)
    divergence = _DivergenceCallback(diverge_ratio) if diverge_ratio > 0 else None
    if divergence is not None:
        callbacks.append(divergence)
    if callbacks:
        solver.setCallbacks(callbacks)
    t0 = time.perf_counter()
    done, previous, converged, idle_run = 0, None, False, 0
    while done < max_iter:
        n = max_iter - done if chunk <= 0 else min(chunk, max_iter - done)
        left = cfg.max_solve_time - (time.perf_counter() - t0)
        if left <= 0.0:
            log.warning("CSQP: stopped at the %.0f s cap", cfg.max_solve_time)
            break
        solver.max_solve_time = left
        if lm is not None:
            before = [np.array(u) for u in us]
            converged = bool(solver.solve(list(xs), list(us), 1, False, lm.reg))
            lm.update(solver, before)
            done += 1  # a call that accepts no step costs its QP too
        else:
            started = time.perf_counter()
            converged = bool(solver.solve(list(xs), list(us), n, False, _reginit(cfg.csqp_reg)))
            done += int(solver.iter)
            stats.calls.append(int(solver.iter))
            if solver.iter == 0 and not converged:
                stats.idle_calls += 1
                stats.idle_time += time.perf_counter() - started
                idle_run += 1
            else:
                idle_run = 0
        if (callback is not None and callback.fired) or (divergence and divergence.diverged):
            break
        if converged or (chunk <= 0 and lm is None):
            break
        if 0 < cfg.max_idle_calls <= idle_run:
            log.info("CSQP: stopped after %d calls that accepted no step", idle_run)
            break
        if lm is not None and (chunk <= 0 or done % chunk):
            xs, us = solver.xs, solver.us
            continue
        # A call that accepted no step is called again from the same point: the QP's
        # ADMM duals carry over (rho and z restart), so each call runs ``max_qp_iters``
        # more ADMM iterations on the same QP until its step passes the line search (the
        # tilted stairs from (-0.046, -0.019) was polished feasible in 60 iterations
        # after such calls; stopped at the first, it stayed infeasible), up to
        # ``cfg.max_idle_calls`` in a row.
        xs, us = solver.xs, solver.us
        cost = float(solver.cost)
        if early_stop and _stalled(cfg, previous, cost, solver.gap_norm, solver.constraint_norm):
            break
        previous = cost
    plan = callback.solution if callback is not None and callback.fired else None
    if callback is not None and plan is None and callback.done % callback.every:
        plan = stop(solver)  # the last iterate, unless the callback has just tested it
    if plan is not None:
        stats.stopped_feasible, stats.rolled_out, stats.closed = True, plan.rollout, plan.closed
    stats.diverged = bool(divergence and divergence.diverged)
    stats.converged = converged
    stats.solve_time = time.perf_counter() - t0
    stats.iterations = done
    stats.kkt, stats.constraint_norm = float(solver.KKT), float(solver.constraint_norm)
    stats.gap_norm = float(solver.gap_norm)
    result = (plan.xs, plan.us) if plan is not None else solution(solver)
    log.info(
        "CSQP: %d iterations in %.1f s (%d idle calls, %.1f s), converged %s, KKT %.2e, "
        "constraints %.2e, gaps %.2e",
        stats.iterations,
        stats.solve_time,
        stats.idle_calls,
        stats.idle_time,
        stats.converged,
        stats.kkt,
        stats.constraint_norm,
        stats.gap_norm,
    )
    return result


class _LevenbergMarquardt:
    """The regularisation schedule of ``step_control="levenberg-marquardt"``: after each
    one-iteration CSQP call, the step length its merit line search accepted, read off
    the controls (``us_new = us + alpha du``; 0 when it accepted none), sets the next
    call's ``reginit``: divided by ``lm_reg_factor`` after a full step, multiplied by it
    after one of 1/4 or less, kept after 1/2."""

    def __init__(self, cfg: Stage3Config):
        self.cfg, self.reg = cfg, cfg.lm_reg_init
        self.alphas: list[float] = []

    def update(self, solver, us_before) -> None:
        du = np.concatenate([np.ravel(d) for d in solver.du])
        moved = np.concatenate(
            [np.ravel(a) - np.ravel(b) for a, b in zip(solver.us, us_before, strict=True)]
        )
        norm = float(du @ du)
        alpha = 1.0 if norm < 1e-24 else float(moved @ du) / norm
        self.alphas.append(alpha)
        cfg = self.cfg
        if alpha > 0.99:
            self.reg = max(self.reg / cfg.lm_reg_factor, cfg.lm_reg_min)
        elif alpha < 0.3:
            self.reg = min(self.reg * cfg.lm_reg_factor, cfg.lm_reg_max)


def _reginit(value: float | None) -> float:
    """CSQP's ``reginit`` for a config's regularisation (NaN: mim-solvers' reg_min)."""
    return float("nan") if value is None else float(value)


def _stalled(cfg: Stage3Config, previous: float | None, cost: float, gaps, violation) -> bool:
    """The early-stop rule: consistent (gaps and violation ≤ ``early_stop_gap``) and the
    cost moved by at most ``early_stop_cost_rtol`` (relative) since the last check."""
    if previous is None or max(gaps, violation) > cfg.early_stop_gap:
        return False
    return abs(previous - cost) <= cfg.early_stop_cost_rtol * max(abs(cost), 1e-12)


def run_fddp(
    problem: crocoddyl.ShootingProblem, xs, us, stats: PassStats, cfg: Stage3Config, iters: int
):
    """Pass 1 with crocoddyl's FDDP: up to ``iters`` iterations in one call
    (FDDP takes no constraints; the problem carries the limit barriers). One call, not
    chunks: each new call restarts FDDP's step-length and regularisation schedule, and on
    hole_step_over ten 10-iteration calls left gaps 0.19 where one 80-iteration call
    closed them to 1e-13. Returns the solver; fills ``stats``."""
    solver = crocoddyl.SolverFDDP(problem)
    t0 = time.perf_counter()
    stats.converged = bool(solver.solve(list(xs), list(us), iters, False))
    stats.iterations = int(solver.iter)
    stats.solve_time = time.perf_counter() - t0
    stats.gap_norm, stats.constraint_norm = float(solver.ffeas), float("nan")
    log.info(
        "FDDP: %d iterations in %.1f s, gaps %.2e", stats.iterations, stats.solve_time,
        stats.gap_norm,
    )  # fmt: skip
    return solver


def solution(solver) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Copies of the solver's states and controls."""
    return [np.array(x) for x in solver.xs], [np.array(u) for u in solver.us]


def build_shooting_problem(
    ctx: RobotContext,
    cfg: Stage3Config,
    problem: Stage3Problem,
    ts: np.ndarray,
    pairs_per_knot: list[list[int]] | None = None,
    lower_per_knot: list[dict[int, float] | None] | None = None,
    *,
    limit_barrier: bool = False,
) -> crocoddyl.ShootingProblem:
    """The shooting problem on knot times ``ts`` [s]: per knot, the collision pair ids it
    constrains and optional lower bounds [m] overriding their margins; ``limit_barrier``:
    the joint limits as barrier costs too (`problem.knot_model`)."""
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
            collision_lower=lower_per_knot[k],
            limit_barrier=limit_barrier,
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


def contact_forces(ctx, shooting, xs, us, frames) -> dict[str, np.ndarray]:
    """Per contact frame, the (N, 6) world-aligned wrenches [N, N m] of ``(xs, us)``
    under the running models of ``shooting``."""
    return model_forces(shooting.runningModels, xs, us, frames)


def knot_forces(ctx, cfg, problem, ts, xs, us, frames) -> dict[str, np.ndarray]:
    """`contact_forces` under the pass-1 models of knot times ``ts`` [s], built one knot at
    a time: a whole 376-knot problem holds 1.2 GB (3.3 MB a knot, 1.7 MB of it the
    knot's Pinocchio data), which then need not outlive pass 1."""
    models = (knot_model(ctx, cfg, problem, t) for t in ts[:-1])
    return model_forces(models, xs, us, frames)


def model_forces(models, xs, us, frames) -> dict[str, np.ndarray]:
    """Per contact frame, the (N, 6) world-aligned wrenches [N, N m] of ``(xs, us)`` under
    the action ``models`` (one per knot)."""
    out = {f: np.zeros((len(us), 6)) for f in frames}
    for k, m in enumerate(models):
        d = m.createData()
        m.calc(d, xs[k], us[k])
        for name, cd in d.differential.multibody.contacts.contacts.todict().items():
            out[name][k] = cd.f.vector
    return out


def pass2_config(cfg: Stage3Config) -> Stage3Config:
    """Pass-2 weights and QP budget: the collision pass and the polish use them."""
    return dataclasses.replace(
        cfg,
        w_friction_barrier=cfg.w_friction_barrier_pass2,
        max_qp_iters=cfg.max_qp_iters_pass2,
        w_goal=cfg.w_goal_pass2,
        csqp_reg=cfg.csqp_reg_pass2,
        step_control=cfg.step_control_pass2,
    )
