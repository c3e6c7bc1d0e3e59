"""The flat-ground two-phase Stage-3 problem shared by the Stage-3 tests (loaded by the
``flat`` fixture of this folder's conftest): double support while the CoM moves over the
left foot, then single support while the right foot and knee lift."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from cwbp_gym.robot import g1
from cwbp_planner.stage3 import Stage3Config, Stage3Phase, Stage3Problem, SurfaceContact
from cwbp_planner.stage3.csqp import build_shooting_problem, make_solver
from cwbp_planner.stage3.reference import schedule_reference
from cwbp_planner.stage3.testbed import ik_collisions as ik_collisions_of

SWING = 1.0  # [s] per phase
LIFT = 0.08  # [m] swing-foot height


def problem(ctx, *, palm_shift: float = 0.0, ik_collisions: bool = True) -> Stage3Problem:
    """Double support (CoM moves over the left foot), then single support while the
    right foot and knee lift by ``LIFT``. ``palm_shift`` [m] drags both palm guides towards
    +y (into the torso for the right palm: a case built to collide); ``ik_collisions``
    keeps the IK reference free of self-collisions (as the pipeline does)."""
    m = ctx.model
    data = m.createData()
    q0 = pin.neutral(m)
    q0[7:] = g1.standing_joint_positions()
    pin.framesForwardKinematics(m, data, q0)
    q0[2] -= min(data.oMf[m.getFrameId(f)].translation[2] for f in g1.FOOT_FRAMES)
    pin.framesForwardKinematics(m, data, q0)
    p0 = {f: data.oMf[m.getFrameId(f)].translation.copy() for f in g1.PLANNING_FRAMES}
    eye = np.eye(3)

    def on_floor(frame: str) -> SurfaceContact:
        return SurfaceContact(frame=frame, position=p0[frame], rotation=eye, mu=0.7)

    def guide(t: float) -> dict[str, np.ndarray]:
        ref = {f: p.copy() for f, p in p0.items()}
        shift = 0.5 - 0.5 * np.cos(np.pi * min(t / SWING, 1.0))
        ref["torso"][1] += shift * (p0["left_foot"][1] - 0.01)
        for palm in g1.PALM_FRAMES:
            ref[palm][1] += shift * palm_shift
        if t > SWING:
            bump = LIFT * np.sin(np.pi * min((t - SWING) / SWING, 1.0))
            ref["right_foot"][2] += bump
            ref["right_knee"][2] += bump
        return ref

    tracked = ("torso", "right_foot", "right_knee") + (g1.PALM_FRAMES if palm_shift else ())
    problem = Stage3Problem(
        phases=(
            Stage3Phase(duration=SWING, contacts=(on_floor("left_foot"), on_floor("right_foot"))),
            Stage3Phase(duration=SWING, contacts=(on_floor("left_foot"),)),
        ),
        x0=np.concatenate([q0, np.zeros(m.nv)]),
        frame_reference=guide,
        state_reference=lambda t: np.concatenate([q0, np.zeros(m.nv)]),
        tracked_frames=tracked,
    )
    collisions = ik_collisions_of(ctx, Stage3Config(), problem.phases) if ik_collisions else None
    reference, _, _ = schedule_reference(m, q0, problem.phases, guide, collisions=collisions)
    return dataclasses.replace(problem, state_reference=reference)


# Tight QPs and enough SQP iterations to converge on this small problem (the defaults
# trade QP accuracy for speed on long plans); the merit line search, the balanced seed
# and the early stop, under which it converges (the filter stalls here at KKT 0.1); no
# feasibility stop, so the passes' own mechanics decide where they end.
CFG = Stage3Config(
    line_search="merit",
    seed="balanced",
    early_stop_every=10,
    feasibility_check_every=0,
    self_collision=False,
    environment_collision=False,
    max_qp_iters=200,
    eps_abs=1e-4,
    max_iter_pass1=60,
    max_iter_pass2=40,
)


def seeded_solver(ctx, problem: Stage3Problem, cfg: Stage3Config):
    """A CSQP solver on ``problem``'s pass-1 shooting problem (no collision rows) under
    ``cfg``, and its seed: the IK reference states from ``problem.x0`` and quasi-static
    torques. Returns ``(shooting, solver, xs0, us0)``."""
    ts = problem.knot_times(cfg.dt)
    xs0 = [np.asarray(problem.state_reference(t), float) for t in ts]
    xs0[0] = np.asarray(problem.x0, float)
    shooting = build_shooting_problem(ctx, cfg, problem, ts)
    us0 = list(shooting.quasiStatic(xs0[:-1]))
    return shooting, make_solver(shooting, cfg), xs0, us0
