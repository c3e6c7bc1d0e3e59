"""The polish: more CSQP iterations for a Stage-3 plan that the independent check rejects
by a little, and the policy that decides when to run it and which result to keep.

`polish_stage3` runs one polish (pass-2 costs, merit line search, tighter QPs, the pairs
near the plan's own trajectory hard and held where they are); `polish_plan` runs it up to
``polish_rounds`` times and keeps the best of the plan and its polishes by the independent check
(`feasibility.check_plan`), measured by `violation`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cwbp_planner.stage3.collision_pass import (
    active_collision_pairs,
    effective_distances,
    feasible_test,
    union_pairs,
)
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import (
    PassStats,
    Stage3Result,
    build_shooting_problem,
    contact_forces,
    make_solver,
    pass2_config,
    run_csqp,
)
from cwbp_planner.stage3.feasibility import FeasibilityReport, check_result, violation
from cwbp_planner.stage3.problem import RobotContext, Stage3Problem
from cwbp_planner.stage3.tolerances import PENETRATION_TOL


def wants_polish(report: FeasibilityReport, cfg: Stage3Config) -> bool:
    """Whether an infeasible plan is worth `polish_stage3`: it misses by a little
    (``polish_below``) or is shallow enough (``polish_gate_penetration``) for the polish
    to pull its pairs out while it closes the gaps and limits."""
    if report.feasible or cfg.polish_iters <= 0:
        return False
    return (
        violation(report) <= cfg.polish_below
        or report.max_penetration <= cfg.polish_gate_penetration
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
            for row in effective_distances(ctx, cfg, result.xs, active)
        ]
    cfgp = dataclasses.replace(
        pass2_config(cfg),
        max_qp_iters=cfg.polish_max_qp_iters,
        eps_abs=cfg.polish_eps_abs,
        line_search="merit",
        early_stop_every=cfg.polish_early_stop_every,
    )
    shooting = build_shooting_problem(ctx, cfgp, problem, ts, active, lower_per_knot=lower)
    solver = make_solver(shooting, cfgp)
    n_active = sum(len(a) for a in active) if active else 0
    stats = PassStats(collision_constraints=n_active)
    stop = feasible_test(ctx, cfg, problem, ts)
    xs, us = run_csqp(solver, xs, us, cfg.polish_iters, stats, cfgp, stop=stop)
    return dataclasses.replace(
        result,
        xs=np.asarray(xs),
        us=np.asarray(us),
        forces=contact_forces(ctx, shooting, xs, us, sorted(result.forces)),
        passes={**result.passes, "polish": stats},
    )


def polish_plan(
    ctx: RobotContext,
    problem: Stage3Problem,
    cfg: Stage3Config,
    result: Stage3Result,
    report: FeasibilityReport,
) -> tuple[Stage3Result, FeasibilityReport]:
    """`polish_stage3` ``result``, then again, up to ``cfg.polish_rounds`` polishes in
    all: from the same start with the pairs it ran into too when it ended deeper than
    ``polish_penetration`` (and than its start), or from its own end when it got better
    and is still worth a polish; a polish that did neither ends the rounds. Returns the
    best of ``result`` and the polishes by the independent check, its passes recording
    each polish ("polish", "polish2", ...; ``rejected`` unless kept)."""
    tried = []
    start, start_report, also = result, report, None
    names = ["polish", *(f"polish{i}" for i in range(2, cfg.polish_rounds + 1))]
    for name in names:
        polished = polish_stage3(problem, cfg, ctx, start, also=also)
        stats = polished.passes.pop("polish")
        rep = check_result(ctx, problem, polished, cfg)
        tried.append((name, stats, polished, rep))
        if rep.max_penetration > max(cfg.polish_penetration, start_report.max_penetration):
            also = active_collision_pairs(ctx, cfg, problem, start.t, polished.xs)
        elif violation(rep) < violation(start_report) and wants_polish(rep, cfg):
            start, start_report, also = polished, rep, None
        else:
            break
    best_result, best_report = result, report
    for _, _, polished, rep in tried:
        if violation(rep) < violation(best_report):
            best_result, best_report = polished, rep
    for _name, stats, polished, _ in tried:
        stats.rejected = polished is not best_result
    passes = {**result.passes, **{name: stats for name, stats, _, _ in tried}}
    return dataclasses.replace(best_result, passes=passes), best_report
