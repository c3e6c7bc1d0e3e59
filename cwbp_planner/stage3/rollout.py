"""The closed-loop rollout of a Stage-3 plan: a dynamically consistent trajectory near a
multiple-shooting iterate that still has gaps.

CSQP closes its dynamics gaps only as fast as its line search lets it: the plans that end
infeasible mostly end on a defect of 1e-3 to 1e-2 with every other check met (the polish
spends up to 100 iterations, 240 s, on that last decade). Simulating the plan's own
dynamics with the time-varying feedback of a Riccati recursion around it,

    u_k = clip(ū_k − K_k (x̂_k ⊖ x̄_k), ±τ_max),   x̂_{k+1} = f(x̂_k, u_k),   x̂_0 = x_0,

gives a trajectory with no gaps at all (the same Euler-integrated contact dynamics the
independent check recomputes) that stays within the gaps' effect of the iterate, since
``K`` stabilises the linearised dynamics about it. Whether that rollout is a plan is the
independent check's verdict, as for any other trajectory: limits, cones, contacts on
their patches and penetration are measured on it again.
"""

from __future__ import annotations

from collections.abc import Sequence

import crocoddyl
import numpy as np

from cwbp_planner.stage3.problem import RobotContext


def feedback_gains(shooting: crocoddyl.ShootingProblem, xs, us) -> list[np.ndarray]:
    """The (nu, ndx) feedback gains of crocoddyl's DDP backward pass at ``(xs, us)`` on
    ``shooting``'s costs and dynamics (the Riccati recursion of its LQ approximation; its
    constraints are not part of it)."""
    ddp = crocoddyl.SolverDDP(shooting)
    ddp.setCandidate(list(xs), list(us), False)
    ddp.calcDiff()
    for reg in (1e-9, 1e-6, 1e-3, 1.0):
        # DDP raises when a Quu is not positive definite: regularise until it is.
        ddp.preg = ddp.dreg = reg
        try:
            ddp.backwardPass()
        except ArithmeticError:
            continue
        return [np.array(k) for k in ddp.K]
    raise ArithmeticError("closed-loop rollout: the backward pass failed at every regularisation")


def closed_loop_rollout(
    ctx: RobotContext,
    models: Sequence[crocoddyl.ActionModelAbstract],
    x0: np.ndarray,
    xs,
    us,
    gains: Sequence[np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The rollout of the running ``models``' dynamics from ``x0`` tracking ``(xs (N+1,
    nx), us (N, nu))`` with feedback ``gains`` ((nu, ndx) per knot: CSQP's ``K``, or
    `feedback_gains`), torques clipped to the robot's effort limits [N m]. Returns
    ``(xs (N+1, nx), us (N, nu))`` with no dynamics gaps. The models are evaluated on
    data of their own, so a solver that holds them is left as it was. A rollout that
    turns non-finite (it diverged) raises ``FloatingPointError``."""
    xs, us = np.asarray(xs, dtype=float), np.asarray(us, dtype=float)
    state, effort = ctx.state, np.asarray(ctx.effort, dtype=float)
    x_out, u_out = np.empty_like(xs), np.empty_like(us)
    x = np.array(x0, dtype=float)
    x_out[0] = x
    for k, model in enumerate(models):
        u = np.clip(us[k] - np.asarray(gains[k]) @ state.diff(xs[k], x), -effort, effort)
        data = model.createData()
        model.calc(data, x, u)
        x = np.array(data.xnext)
        if not np.isfinite(x).all():
            raise FloatingPointError(f"closed-loop rollout diverged at knot {k + 1}")
        x_out[k + 1], u_out[k] = x, u
    return x_out, u_out
