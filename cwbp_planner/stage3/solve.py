"""Stage 3 solve: two passes (paper §IV-D).

Pass 1 tracks the guides under dynamics, limits and (barrier or hard) friction: CSQP with
the constraints hard, crocoddyl's FDDP with them as barriers, or FDDP then CSQP; with
``pass1_collisions`` it also constrains the collision pairs near the IK reference, and a
pass 1 the independent check accepts is the plan. Pass 2 (`collision_pass`, CSQP)
rebuilds the problem with the signed-distance constraints of every pair that comes within
``collision_activation`` of contact at a knot of the pass-1 solution, and warm-starts a
new solver from pass 1.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cwbp_planner.stage3.collision_pass import active_collision_pairs, feasible_test, solve_pass2
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import (
    PassStats,
    Stage3Result,
    build_shooting_problem,
    knot_forces,
    make_solver,
    run_csqp,
    run_fddp,
    solution,
)
from cwbp_planner.stage3.problem import RobotContext, Stage3Problem
from cwbp_planner.stage3.seed import balanced_controls


def solve_stage3(
    problem: Stage3Problem,
    cfg: Stage3Config,
    ctx: RobotContext | None = None,
    *,
    pass1: tuple[list[np.ndarray], list[np.ndarray]] | None = None,
    only_pass1: bool = False,
) -> Stage3Result:
    """Solve Stage 3 for ``problem`` from its seed (IK reference states; ``cfg.seed``
    torques). ``pass1``: a pass-1 solution ``(xs, us)`` to start pass 2 from instead of
    solving pass 1 again; ``only_pass1``: pass 1's plan, without the collision pass."""
    ctx = ctx or RobotContext.build(problem.obstacles)
    ts = problem.knot_times(cfg.dt)
    xs0 = problem.seed_states(ts)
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
        if cfg.pass1_solver in ("fddp", "fddp-csqp"):
            barriers = build_shooting_problem(ctx, cfg, problem, ts, limit_barrier=True)
            iters = cfg.max_iter_pass1 if cfg.pass1_solver == "fddp" else cfg.fddp_iters
            xs, us = solution(run_fddp(barriers, xs, us, stats, cfg, iters))
            barriers = None
        if cfg.pass1_solver in ("csqp", "fddp-csqp"):
            before = stats.iterations, stats.solve_time  # FDDP's, if it ran
            constrained, stop = shooting, None
            if cfg.pass1_collisions and (cfg.self_collision or cfg.environment_collision):
                # The pairs near the (collision-free) IK reference, hard from the start:
                # without them pass 1 follows the guides 5-10 cm into the sill and the
                # other leg, and pass 2 has to pull it out. A pass 1 the independent
                # check accepts is the plan (pass 2 is skipped).
                near = active_collision_pairs(ctx, cfg, problem, ts, np.asarray(xs0))
                stats.collision_constraints = sum(len(a) for a in near)
                constrained = build_shooting_problem(ctx, cfg, problem, ts, near)
                stop = feasible_test(ctx, cfg, problem, ts)
            start = xs, us
            filtered = cfg.line_search == "filter" and cfg.step_control == "mim"
            ratio = cfg.pass1_divergence if filtered else 0.0
            solver = make_solver(constrained, cfg)
            xs, us = run_csqp(
                solver, xs, us, cfg.max_iter_pass1, stats, cfg, stop=stop, diverge_ratio=ratio
            )
            stats.iterations += before[0]
            stats.solve_time += before[1]
            if stats.diverged:
                # The filter ran away (cost and gaps up together): pass 1 again from
                # where it started, under the merit line search.
                stats.rejected = True
                passes["pass1_filter"] = passes.pop("pass1")
                stats = passes.setdefault("pass1", PassStats())
                merit = dataclasses.replace(cfg, line_search="merit")
                solver = make_solver(constrained, merit)
                xs, us = run_csqp(solver, *start, cfg.max_iter_pass1, stats, merit, stop=stop)
            solver = constrained = None
    # Pass 1's problem holds 1.2 GB on a 15 s plan (3.3 MB a knot): dropped before pass 2
    # builds its own, so a plan holds one problem at a time.
    shooting = None

    done = "pass1" in passes and passes["pass1"].stopped_feasible
    if (cfg.self_collision or cfg.environment_collision) and not (done or only_pass1):
        pass2 = solve_pass2(ctx, cfg, problem, ts, xs, us, passes)
        if pass2 is not None:
            xs, us = pass2

    # The contact forces depend on the contact models, the state and the torques only: the
    # pass-1 models give those of any pass.
    frames = sorted({c.frame for p in problem.phases for c in p.contacts})
    return Stage3Result(
        t=ts,
        xs=np.asarray(xs),
        us=np.asarray(us),
        forces=knot_forces(ctx, cfg, problem, ts, xs, us, frames),
        phase_index=np.array([problem.phase_at(t) for t in ts]),
        passes=passes,
    )
