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
its limit is held there (``LIMIT_WEIGHT``, then clipped to the limit). A joint position or
velocity within ``STATE_LIMIT_MARGIN`` of its limit, or past it, is pulled to that margin
inside (``STATE_LIMIT_WEIGHT`` on the state cost, a target ``δx_i = limit ∓ margin − x_i``):
the passes leave joints 1e-3 to 4e-3 rad past a limit where CSQP's QP stopped short of its
bound, and the check allows 1e-3. Likewise a contact-cone row (unilateral, Coulomb
friction, a foot's centre of pressure, as the check measures them) of a knot's contact
force within ``CONE_MARGIN`` of its bound, or past it, is pulled to that margin inside
through the force's linearisation in (δx, δu) (``CONE_WEIGHT``): iterates the check
rejects by 0.5-3 N on one cone and nothing else are common.

The costs, the collision constraints and every other criterion are the passes'; the
independent check decides whether the closed plan is kept (`close_plan`).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from cwbp_gym.robot import g1
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import PassStats, Stage3Result, model_forces
from cwbp_planner.stage3.feasibility import FeasibilityReport, check_result, cone_rows, violation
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
#: [rad, rad/s] how far inside its limit a joint position or velocity near or past it is
#: pulled: a tenth of the check's ``LIMIT_TOL``, so the second-order change of the last
#: step leaves it inside.
STATE_LIMIT_MARGIN = 1e-4
#: Weight on such a coordinate's distance from its target [per rad², per (rad/s)²],
#: against 1 on the others: the target holds to ~1e-4 of the step.
STATE_LIMIT_WEIGHT = 1e4
#: [N, N m] how far inside its bound a cone row near or past it is pulled: a fifth of the
#: check's ``CONE_TOL``, so that the linearisation error of the last step (the cones are
#: nonlinear in the force, the force in the state) leaves it inside.
CONE_MARGIN = 0.1
#: Weight on such a row's distance from its target [per N², per (N m)²]: 1 N costs 1e2,
#: what a state change of 10 (rad, m) would, so the target holds.
CONE_WEIGHT = 1e2


def close_gaps(
    ctx: RobotContext,
    cfg: Stage3Config,
    problem: Stage3Problem,
    result: Stage3Result,
    steps: int = STEPS,
    floor: float = GAP_FLOOR,
) -> Stage3Result:
    """``result`` after up to ``steps`` gap-closing steps (`GapClosure`), its contact
    forces recomputed; its passes gain a "gap_closure" entry (steps taken, seconds, the
    largest gap left, ``converged`` when that is below ``floor``)."""
    closure = GapClosure(ctx, cfg, problem, result.t)
    xs, us, stats = closure(result.xs, result.us, steps, floor)
    return dataclasses.replace(
        result,
        xs=xs,
        us=us,
        forces=model_forces(closure.models, xs, us, sorted(result.forces)),
        passes={**result.passes, "gap_closure": stats},
    )


class GapClosure:
    """The gap closure of a knot grid ``ts`` (N + 1,) [s] of ``problem``: its knot models
    (the passes' dynamics, built once) and the limits it holds."""

    def __init__(self, ctx: RobotContext, cfg: Stage3Config, problem: Stage3Problem, ts):
        self.models = [knot_model(ctx, cfg, problem, t) for t in np.asarray(ts)[:-1]]
        self.contacts = [
            {c.frame: c for c in problem.phases[problem.phase_at(t)].contacts}
            for t in np.asarray(ts)[:-1]
        ]
        self.state = ctx.state
        self.effort = np.asarray(ctx.effort)
        self.x0 = np.asarray(problem.x0, float)
        m = ctx.model
        nq, nv = m.nq, m.nv
        # State coordinates x[i] with limits, and their tangent rows: joints, then joint
        # velocities (both additive, so x and δx move together).
        self.x_rows = np.r_[7:nq, nq + 6 : nq + nv]
        self.dx_rows = np.r_[6:nv, nv + 6 : 2 * nv]
        self.lower = np.r_[m.lowerPositionLimit[7:], -m.velocityLimit[6:]]
        self.upper = np.r_[m.upperPositionLimit[7:], m.velocityLimit[6:]]

    def __call__(
        self, xs, us, steps: int = STEPS, floor: float = GAP_FLOOR
    ) -> tuple[np.ndarray, np.ndarray, PassStats]:
        """``(xs (N + 1, nx), us (N, nu))`` after up to ``steps`` steps (fewer once the
        largest gap is below ``floor`` with every joint within its limits), and the
        stats."""
        t0 = time.perf_counter()
        xs = [np.array(x) for x in xs]
        us = [np.array(u) for u in us]
        stats = PassStats()
        for _ in range(steps):
            fx, fu, gaps, forces = _linearise(self.models, self.state, self.x0, xs, us)
            costs = self._limit_costs(xs)
            worst = self._cone_costs(forces, costs)
            if max(float(np.abs(f).max()) for f in gaps) < floor and self._within(xs, worst):
                break
            dxs, dus = _min_norm_step(fx, fu, gaps, us, self.effort, costs)
            xs = [np.asarray(self.state.integrate(x, d)) for x, d in zip(xs, dxs, strict=True)]
            us = [np.clip(u + d, -self.effort, self.effort) for u, d in zip(us, dus, strict=True)]
            stats.iterations += 1
        _, _, gaps, _ = _linearise(self.models, self.state, self.x0, xs, us, derivatives=False)
        stats.gap_norm = max(float(np.abs(f).max()) for f in gaps)
        stats.converged = stats.gap_norm < floor
        stats.solve_time = time.perf_counter() - t0
        return np.asarray(xs), np.asarray(us), stats

    def _within(self, xs, cone: float) -> bool:
        """Whether every joint position and velocity of ``xs`` is within its limits and
        the worst cone row (``cone`` [N, N m]) within its bound."""
        v = np.asarray(xs)[:, self.x_rows]
        return bool(np.all((v >= self.lower) & (v <= self.upper))) and cone <= 0.0

    def _limit_costs(self, xs) -> dict[int, _StageCost]:
        """Per knot that has any: the state cost that pulls each coordinate within
        ``STATE_LIMIT_MARGIN`` of its limit (or past it) to that margin inside."""
        costs = {}
        lo, hi = self.lower + STATE_LIMIT_MARGIN, self.upper - STATE_LIMIT_MARGIN
        for k, x in enumerate(xs):
            v = x[self.x_rows]
            near = (v < lo) | (v > hi)
            if k == 0 or not near.any():  # x_0 is the problem's: not the step's to move
                continue
            rows = self.dx_rows[near]
            target = np.where(v[near] < lo[near], lo[near], hi[near]) - v[near]
            cost = costs.setdefault(k, _StageCost(self.state.ndx, self.effort.size))
            w = STATE_LIMIT_WEIGHT - 1.0  # on top of the unit weight every row has
            cost.l_xx[rows, rows] += w
            cost.l_x[rows] -= w * target
        return costs

    def _cone_costs(self, forces, costs: dict[int, _StageCost]) -> float:
        """Add to ``costs`` (per knot k < N) the penalties that pull each cone row of the
        knot's contact forces (``forces``: per knot, {frame: (wrench (6,), df_dx, df_du)})
        within ``CONE_MARGIN`` of its bound (or past it) to that margin inside; returns the
        worst row's value [N, N m] (> 0: violated)."""
        worst = -np.inf
        for k, knot in enumerate(forces):
            for name, (wrench, df_dx, df_du) in knot.items():
                c = self.contacts[k][name]
                rows = cone_rows(wrench, np.asarray(c.rotation), c.mu, c.frame in g1.FOOT_FRAMES)
                for grad, value in rows:
                    worst = max(worst, value)
                    if value < -CONE_MARGIN:
                        continue
                    nc = df_dx.shape[0]
                    a_x, a_u = grad[:nc] @ df_dx, grad[:nc] @ df_du
                    cost = costs.setdefault(k, _StageCost(self.state.ndx, self.effort.size))
                    cost.add_row(a_x, a_u, value + CONE_MARGIN, CONE_WEIGHT)
        return float(worst)


class _StageCost:
    """A knot's quadratic cost on (δx, δu) beyond ½‖δx‖² + ½ δuᵀ R δu:
    ½ δxᵀ l_xx δx + δuᵀ l_ux δx + ½ δuᵀ l_uu δu + l_xᵀ δx + l_uᵀ δu, with l_xx holding the
    unit state weight too."""

    def __init__(self, ndx: int, nu: int):
        self.l_xx, self.l_x = np.eye(ndx), np.zeros(ndx)
        self.l_uu, self.l_ux, self.l_u = np.zeros((nu, nu)), np.zeros((nu, ndx)), np.zeros(nu)

    def add_row(self, a_x: np.ndarray, a_u: np.ndarray, c: float, w: float) -> None:
        """Add ½ w (a_x δx + a_u δu + c)²."""
        self.l_xx += w * np.outer(a_x, a_x)
        self.l_uu += w * np.outer(a_u, a_u)
        self.l_ux += w * np.outer(a_u, a_x)
        self.l_x += w * c * a_x
        self.l_u += w * c * a_u


def close_plan(
    ctx: RobotContext,
    problem: Stage3Problem,
    cfg: Stage3Config,
    result: Stage3Result,
    report: FeasibilityReport,
) -> tuple[Stage3Result, FeasibilityReport]:
    """`close_gaps` a plan the independent check rejects, and keep whichever of the two
    the check finds closer to feasible (`feasibility.violation`); the "gap_closure" pass is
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
    """Per knot: the dynamics Jacobians F_x (ndx, ndx), F_u (ndx, nu), the gaps (the
    first is ``x̂_0 ⊖ x_0``, the plan's start against the problem's) and, with
    ``derivatives``, the contact forces {frame: (world-aligned wrench (6,), df/dx
    (nc, ndx), df/du (nc, nu))}."""
    fx, fu, forces = [], [], []
    gaps = [np.asarray(state.diff(xs[0], x0))]
    for k, m in enumerate(models):
        # One knot's data at a time: each holds ~6.5 MB (2 GB for 300 knots).
        d = m.createData()
        m.calc(d, xs[k], us[k])
        if derivatives:
            m.calcDiff(d, xs[k], us[k])
            fx.append(np.array(d.Fx))
            fu.append(np.array(d.Fu))
            forces.append(
                {
                    name: (np.array(cd.f.vector), np.array(cd.df_dx), np.array(cd.df_du))
                    for name, cd in d.differential.multibody.contacts.contacts.todict().items()
                }
            )
        gaps.append(np.asarray(state.diff(xs[k + 1], d.xnext)))
    return fx, fu, gaps, forces


def _min_norm_step(fx, fu, gaps, us, effort, costs=None):
    """The LQR step of the module docstring: (δx_0..δx_N, δu_0..δu_{N-1}). ``costs``: per
    knot k that has one, its `_StageCost` in place of ½ ‖δx‖²."""
    costs = costs or {}
    n = len(fx)
    ndx = gaps[0].size
    plain = _StageCost(ndx, len(effort))
    last = costs.get(n, plain)
    v_xx, v_x = last.l_xx, last.l_x
    gains = [None] * n
    for k in reversed(range(n)):
        a, b, f = fx[k], fu[k], gaps[k + 1]
        c = costs.get(k, plain)
        r = np.where(np.abs(us[k]) >= effort - LIMIT_BAND, LIMIT_WEIGHT, TORQUE_WEIGHT)
        vb, vf = v_xx @ b, v_xx @ f + v_x
        q_uu = np.diag(r) + c.l_uu + b.T @ vb
        q_ux = c.l_ux + vb.T @ a
        q_u = c.l_u + b.T @ vf
        chol = np.linalg.cholesky(q_uu)
        big_k = -_cho_solve(chol, q_ux)
        small_k = -_cho_solve(chol, q_u)
        gains[k] = (big_k, small_k)
        v_xx = c.l_xx + a.T @ v_xx @ a + q_ux.T @ big_k
        v_xx = 0.5 * (v_xx + v_xx.T)
        v_x = c.l_x + a.T @ vf + q_ux.T @ small_k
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
