"""Stage 3 warm-started from a plan of the same sequence at another spawn.

Plans of one sequence differ with the spawn only where the start contacts are held: the
contacts a frame takes after it first leaves its start pose are the same world targets
from every spawn (`testbed.stage3_phases`), and the knot grid is the same. So a plan from
a spawn a few centimetres away is nearly a plan from this one. `retarget_states` moves it
there, knot by knot, with a damped least-squares step of the posture that moves every
held contact frame by the change of its target (a swing frame by that change interpolated
in time between the knots that hold it). `warm_attempt` then closes the result's dynamics
gaps (`gap_closure`), polishes it (`polish`) when the independent check still rejects it
by a little, and closes it again: the same finishing steps a plan from scratch ends with,
without its two passes. `solve_warm` tries a few nearby sources so, closest first, until
one ends feasible. A warm start that ends infeasible is planned from scratch too
(`pipeline.plan`), so it loses no plan the two passes find (up to their wall-clock caps).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from cwbp_gym.dataset import Plan
from cwbp_gym.errors import CwbpError
from cwbp_gym.robot import FOOT_FRAMES
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import PassStats, Stage3Result
from cwbp_planner.stage3.feasibility import FeasibilityReport, check_plan, violation
from cwbp_planner.stage3.gap_closure import close_plan
from cwbp_planner.stage3.polish import polish_plan, wants_polish
from cwbp_planner.stage3.problem import RobotContext, Stage3Phase, Stage3Problem, phase_index

#: Weight of the base translation against the other tangent directions (1) in the
#: retargeting step: a spawn shift is a shift of the whole robot while only start contacts
#: are held, so the step should take it from the base rather than bend the legs.
BASE_TRANSLATION_WEIGHT = 0.1
#: Gauss-Newton steps per knot: the contact frames then sit within ~1e-6 m of their moved
#: targets for spawn shifts of a few cm (one step leaves the rotation's second-order term).
RETARGET_STEPS = 2
#: Joint positions are kept this far inside their limits [rad] after the step.
LIMIT_INSET = 1e-4


def frame_shifts(
    source_phases: tuple[Stage3Phase, ...], phases: tuple[Stage3Phase, ...], ts: np.ndarray
) -> dict[str, np.ndarray]:
    """Per contact frame, its shift (N + 1, 3) [m] at each knot time ``ts`` [s]: the change
    of its target from ``source_phases`` to ``phases`` where a phase holds it, linearly
    interpolated in time between those knots (and held at the first and last one)."""
    if len(source_phases) != len(phases):
        raise CwbpError(
            f"warm start: the source plan has {len(source_phases)} contact phases, "
            f"this problem {len(phases)}"
        )
    frames = sorted({c.frame for p in phases for c in p.contacts})
    shift = {f: np.full((len(ts), 3), np.nan) for f in frames}
    for k, t in enumerate(ts):
        i = phase_index(phases, t)
        src = {c.frame: c for c in source_phases[i].contacts}
        for c in phases[i].contacts:
            if c.frame not in src:
                raise CwbpError(
                    f"warm start: phase {i} holds {c.frame} here but not in the source plan"
                )
            shift[c.frame][k] = np.asarray(c.position) - np.asarray(src[c.frame].position)
    for s in shift.values():
        held = ~np.isnan(s[:, 0])
        for j in range(3):
            s[:, j] = np.interp(ts, ts[held], s[held, j])
    return shift


def retarget_states(
    ctx: RobotContext,
    source_phases: tuple[Stage3Phase, ...],
    phases: tuple[Stage3Phase, ...],
    ts: np.ndarray,
    xs: np.ndarray,
    x0: np.ndarray,
) -> np.ndarray:
    """The states ``xs`` (N + 1, nq + nv) of a plan for ``source_phases`` moved to
    ``phases`` (the same sequence from another spawn; knot times ``ts`` [s]): per knot,
    `RETARGET_STEPS` damped least-squares steps of the posture (base translation weighted
    by `BASE_TRANSLATION_WEIGHT`) moving each contact frame by its `frame_shifts` (feet:
    position and orientation, palms and knees: position), the time derivative of the
    correction added to the velocities, joints clipped inside their limits, and the
    first state replaced by this problem's start ``x0``."""
    model, nq = ctx.model, ctx.model.nq
    data = model.createData()
    shifts = frame_shifts(source_phases, phases, ts)
    fids = {f: model.getFrameId(f) for f in shifts}
    scale = np.ones(model.nv)
    scale[:3] = BASE_TRANSLATION_WEIGHT
    xs = np.array(xs, dtype=float)
    qs = xs[:, :nq].copy()
    dqs = np.zeros((len(ts), model.nv))
    for k in range(len(ts)):
        q = qs[k]
        targets = {}
        pin.framesForwardKinematics(model, data, q)
        for f, fid in fids.items():
            m = data.oMf[fid]
            targets[f] = (m.translation + shifts[f][k], m.rotation.copy())
        for _ in range(RETARGET_STEPS):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            rows, err = [], []
            for f, fid in fids.items():
                jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
                m = data.oMf[fid]
                dp = targets[f][0] - m.translation
                if f in FOOT_FRAMES:
                    dr = pin.log3(targets[f][1] @ m.rotation.T)
                    rows.append(jac)
                    err.append(np.r_[dp, dr])
                else:
                    rows.append(jac[:3])
                    err.append(dp)
            a = np.vstack(rows) * scale  # in scaled coordinates y = dq / scale
            b = np.concatenate(err)
            y = a.T @ np.linalg.solve(a @ a.T + 1e-8 * np.eye(len(b)), b)
            q = pin.integrate(model, q, y * scale)
        dqs[k] = pin.difference(model, qs[k], q)
        qs[k] = q
    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    qs[:, 7:] = np.clip(qs[:, 7:], lo + LIMIT_INSET, hi - LIMIT_INSET)
    xs[:, :nq] = qs
    xs[:, nq:] += np.gradient(dqs, ts, axis=0)
    xs[0] = x0
    return xs


def check_source(plan: Plan, sequence: str, knee_style: str, ts: np.ndarray) -> None:
    """`CwbpError` unless ``plan`` can warm-start a plan of ``sequence`` with
    ``knee_style`` on knot times ``ts`` [s]: a dynamic plan of that sequence and knee style
    on the same grid."""
    where = f"warm start from plan {plan.job_id}"
    if plan.sequence != sequence or plan.knee_style != knee_style:
        raise CwbpError(
            f"{where}: it plans {plan.sequence} ({plan.knee_style} knees), "
            f"this job {sequence} ({knee_style} knees)"
        )
    if plan.tau is None:
        raise CwbpError(f"{where}: a {plan.plan_kind} plan has no torques")
    if len(plan.t) != len(ts) or not np.allclose(plan.t, ts, atol=1e-9):
        raise CwbpError(
            f"{where}: its {len(plan.t)} knots over {plan.t[-1]:.2f} s are not this "
            f"problem's {len(ts)} over {ts[-1]:.2f} s"
        )


def warm_start_result(
    ctx: RobotContext,
    cfg: Stage3Config,
    problem: Stage3Problem,
    source: Plan,
    source_phases: tuple[Stage3Phase, ...],
) -> tuple[Stage3Result, FeasibilityReport]:
    """``source`` (its states retargeted by `retarget_states`, its torques as they are)
    as a Stage-3 result of ``problem``, with a "warm_start" pass, and its independent
    check, whose contact wrenches are the result's forces (crocoddyl's knot models would
    give the same wrenches at 4.5 s a plan, most of a retargeting)."""
    ts = problem.knot_times(cfg.dt)
    xs = retarget_states(
        ctx, source_phases, problem.phases, ts, np.c_[source.q, source.v], problem.x0
    )
    us = np.asarray(source.tau, dtype=float)
    report = check_plan(ctx, problem, ts, xs, us, gains=cfg.contact_gains, dt=cfg.dt)
    frames = sorted({c.frame for p in problem.phases for c in p.contacts})
    zero = np.zeros((len(us), 6))
    guess = Stage3Result(
        t=ts,
        xs=xs,
        us=us,
        forces={f: report.forces.get(f, zero) for f in frames},
        phase_index=np.array([problem.phase_at(t) for t in ts]),
        passes={"warm_start": PassStats()},
    )
    return guess, report


def warm_attempt(
    ctx: RobotContext,
    problem: Stage3Problem,
    cfg: Stage3Config,
    source: Plan,
    source_phases: tuple[Stage3Phase, ...],
) -> tuple[Stage3Result, FeasibilityReport]:
    """Stage 3 from one source plan: its retargeted guess (`warm_start_result`), the gap
    closure, the polish when the check still rejects it by a little
    (`polish.wants_polish`), the closure again. The plan and its independent check."""
    guess, report = warm_start_result(ctx, cfg, problem, source, source_phases)
    result, report = close_plan(ctx, problem, cfg, guess, report)
    if wants_polish(report, cfg):
        result, report = polish_plan(ctx, problem, cfg, result, report)
        result, report = close_plan(ctx, problem, cfg, result, report)
    return result, report


def solve_warm(
    ctx: RobotContext,
    problem: Stage3Problem,
    cfg: Stage3Config,
    candidates: list[tuple[Plan, tuple[Stage3Phase, ...]]],
) -> tuple[Stage3Result, FeasibilityReport]:
    """Stage 3 from the source plans ``candidates`` (each with its contact phases, closest
    first), one `warm_attempt` after another until the check accepts one: which nearby
    plan the retargeting and polish can finish is not which is closest (on the v12
    leave-one-out's five failures the second-closest source gave three feasible plans),
    nor which closes best (`docs/benchmark/warm_start.md`). Returns the attempt closest to
    feasible (`feasibility.violation`; the earlier on a tie) and its check; each other
    attempt's passes are kept too, renamed "candidate{i}_{pass}" and marked rejected."""
    if not candidates:
        raise CwbpError("warm start: no source plan to start from")
    attempts = []
    for source, phases in candidates:
        attempts.append(warm_attempt(ctx, problem, cfg, source, phases))
        if attempts[-1][1].feasible:
            break
    kept = min(range(len(attempts)), key=lambda i: (violation(attempts[i][1]), i))
    result, report = attempts[kept]
    passes = dict(result.passes)
    for i, (other, _) in enumerate(attempts):
        if i != kept:
            for name, st in other.passes.items():
                passes[f"candidate{i}_{name}"] = dataclasses.replace(st, rejected=True)
    return dataclasses.replace(result, passes=passes), report
