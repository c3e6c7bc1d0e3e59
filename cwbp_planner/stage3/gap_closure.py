"""Gap closure: Gauss-Newton steps that make a Stage-3 plan's dynamics exact.

A multiple-shooting plan keeps small dynamics gaps ``f_{k+1} = f(x_k, u_k) ⊖ x_{k+1}``
where its solver stopped; the independent check rejects a plan whose largest gap (its
dynamics defect) exceeds ``DEFECT_TOL``. One step solves the linearised dynamics for the
smallest correction that closes every gap,

    min Σ_k ½‖δx_k‖² + ½ δu_kᵀ R_k δu_k   s.t.   δx_{k+1} = F_x δx_k + F_u δu_k + f_{k+1},
                                              δx_0 = x̂_0 ⊖ x_0,

by a Riccati recursion (an LQR on the plan's own linearisation), and applies it in full:
the gaps left are second order in the step, so each step squares them (1.8e-3 → 1.8e-7 →
1e-13 on obstructed_left_step from (−0.0210, +0.0355) of the v10 row). Torques are cheap
to change and states dear (``TORQUE_WEIGHT``), so the correction goes into the torques
and leaves the kinematics (contacts, clearances) where the passes put them; a torque at
its limit is held there (``LIMIT_WEIGHT``, then clipped to the limit).

The costs, the collision constraints and every other criterion are the passes'; the
independent check decides whether the closed plan is kept (`close_plan`).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import PassStats, Stage3Result, model_forces
from cwbp_planner.stage3.feasibility import FeasibilityReport
from cwbp_planner.stage3.polish import check_result, violation
from cwbp_planner.stage3.problem import RobotContext, Stage3Problem, knot_model

#: Gauss-Newton steps: each squares the largest gap, so two bring the 1.6e-3 to 3.3e-2
#: defects of five `cwbp-g1-v10` near-misses to 3e-11 to 4e-13 (1e-5 to 2e-7 after one).
STEPS = 2
#: [rad, m, rad/s, m/s] largest gap below which no further step is taken.
GAP_FLOOR = 1e-9
#: Weight on a torque change [per (N m)²] against 1 on each state coordinate (rad, m,
#: rad/s, m/s): a 1e-3 rad/s velocity gap at one knot takes about 1e-2 N m of torque
#: (dt M⁻¹ ~ 0.1 per N m) and a 1e-3 change of state, so at 1e-3 the torques take the
#: correction (measured: states moved by at most 3.4e-3, torques by at most 7e-2 N m,
#: on five `cwbp-g1-v10` near-misses).
TORQUE_WEIGHT = 1e-3
#: Weight [per (N m)²] on a torque within ``LIMIT_BAND`` [N m] of its limit: the passes
#: leave torques on their limits, where an unweighted correction pushes them 1-7e-3 N m
#: past (the check allows 1e-3).
LIMIT_WEIGHT = 1e4
LIMIT_BAND = 1e-4


def close_gaps(
    ctx: RobotContext,
    cfg: Stage3Config,
    problem: Stage3Problem,
    result: Stage3Result,
    steps: int = STEPS,
    floor: float = GAP_FLOOR,
) -> Stage3Result:
    """``result`` after up to ``steps`` gap-closing steps (fewer once its largest gap is
    below ``floor``), its contact forces recomputed; its passes gain a "gap_closure" entry
    (steps taken, seconds, the largest gap left, ``converged`` when that is below
    ``floor``)."""
    t0 = time.perf_counter()
    xs = [np.array(x) for x in result.xs]
    us = [np.array(u) for u in result.us]
    models = [knot_model(ctx, cfg, problem, t) for t in result.t[:-1]]
    state = ctx.state
    effort = np.asarray(ctx.effort)
    x0 = np.asarray(problem.x0, float)
    stats = PassStats()
    for _ in range(steps):
        fx, fu, gaps = _linearise(models, state, x0, xs, us)
        if max(float(np.abs(f).max()) for f in gaps) < floor:
            break
        dxs, dus = _min_norm_step(fx, fu, gaps, us, effort)
        xs = [np.asarray(state.integrate(x, d)) for x, d in zip(xs, dxs, strict=True)]
        us = [np.clip(u + d, -effort, effort) for u, d in zip(us, dus, strict=True)]
        stats.iterations += 1
    _, _, gaps = _linearise(models, state, x0, xs, us, derivatives=False)
    stats.gap_norm = max(float(np.abs(f).max()) for f in gaps)
    stats.converged = stats.gap_norm < floor
    stats.solve_time = time.perf_counter() - t0
    frames = sorted(result.forces)
    return dataclasses.replace(
        result,
        xs=np.asarray(xs),
        us=np.asarray(us),
        forces=model_forces(models, xs, us, frames),
        passes={**result.passes, "gap_closure": stats},
    )


def close_plan(
    ctx: RobotContext,
    problem: Stage3Problem,
    cfg: Stage3Config,
    result: Stage3Result,
    report: FeasibilityReport,
) -> tuple[Stage3Result, FeasibilityReport]:
    """`close_gaps` a plan the independent check rejects, and keep whichever of the two
    the check finds closer to feasible (`polish.violation`); the "gap_closure" pass is
    marked ``rejected`` when the plan as it was is kept. A feasible plan is returned as
    it is."""
    if report.feasible:
        return result, report
    closed = close_gaps(ctx, cfg, problem, result)
    closed_report = check_result(ctx, problem, closed, cfg)
    if violation(closed_report) < violation(report):
        return closed, closed_report
    closed.passes["gap_closure"].rejected = True
    return dataclasses.replace(result, passes=closed.passes), report


def _linearise(models, state, x0, xs, us, *, derivatives: bool = True):
    """Per knot: the dynamics Jacobians F_x (ndx, ndx), F_u (ndx, nu) and the gaps; the
    first gap is ``x̂_0 ⊖ x_0`` (the plan's start against the problem's)."""
    fx, fu = [], []
    gaps = [np.asarray(state.diff(xs[0], x0))]
    for k, m in enumerate(models):
        d = m.createData()
        m.calc(d, xs[k], us[k])
        if derivatives:
            m.calcDiff(d, xs[k], us[k])
            fx.append(np.array(d.Fx))
            fu.append(np.array(d.Fu))
        gaps.append(np.asarray(state.diff(xs[k + 1], d.xnext)))
    return fx, fu, gaps


def _min_norm_step(fx, fu, gaps, us, effort):
    """The LQR step of the module docstring: (δx_0..δx_N, δu_0..δu_{N-1})."""
    n = len(fx)
    ndx = gaps[0].size
    v_xx, v_x = np.eye(ndx), np.zeros(ndx)
    gains = [None] * n
    for k in reversed(range(n)):
        a, b, f = fx[k], fu[k], gaps[k + 1]
        r = np.where(np.abs(us[k]) >= effort - LIMIT_BAND, LIMIT_WEIGHT, TORQUE_WEIGHT)
        vb, vf = v_xx @ b, v_xx @ f + v_x
        q_uu = np.diag(r) + b.T @ vb
        q_ux = vb.T @ a
        chol = np.linalg.cholesky(q_uu)
        big_k = -_cho_solve(chol, q_ux)
        small_k = -_cho_solve(chol, b.T @ vf)
        gains[k] = (big_k, small_k)
        v_xx = np.eye(ndx) + a.T @ v_xx @ a + q_ux.T @ big_k
        v_xx = 0.5 * (v_xx + v_xx.T)
        v_x = a.T @ vf + q_ux.T @ small_k
    dx = gaps[0]
    dxs, dus = [dx], []
    for k in range(n):
        du = gains[k][0] @ dx + gains[k][1]
        dx = fx[k] @ dx + fu[k] @ du + gaps[k + 1]
        dus.append(du)
        dxs.append(dx)
    return dxs, dus


def _cho_solve(chol: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``A⁻¹ rhs`` for ``A = chol cholᵀ``."""
    return np.linalg.solve(chol.T, np.linalg.solve(chol, rhs))
