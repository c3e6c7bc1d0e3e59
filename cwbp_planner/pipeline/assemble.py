"""A Stage-3 result (or an early failure) as a `cwbp_gym.dataset.Plan`, with the
provenance of the job spec it was planned for."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cwbp_gym.dataset import Feasibility, FrameReference, Plan
from cwbp_gym.registry import Sequence, Testbed
from cwbp_gym.robot import END_EFFECTORS, FOOT_FRAMES
from cwbp_planner.build.jobs import JobSpec
from cwbp_planner.guides.schedule import start_pose
from cwbp_planner.guides.types import KinematicGuide
from cwbp_planner.stage3 import RobotContext, Stage3Phase, Stage3Result
from cwbp_planner.stage3.feasibility import FeasibilityReport


def contact_arrays(phases: tuple[Stage3Phase, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Per phase and end effector, whether it is in contact (P, 4) and its surface
    normal (P, 4, 3)."""
    active = np.zeros((len(phases), len(END_EFFECTORS)), bool)
    normals = np.zeros((len(phases), len(END_EFFECTORS), 3))
    for i, p in enumerate(phases):
        for c in p.contacts:
            j = END_EFFECTORS.index(c.frame)
            active[i, j], normals[i, j] = True, np.asarray(c.rotation)[:, 2]
    return active, normals


def provenance(spec: JobSpec) -> dict:
    """The plan fields that identify its job (the same as the build driver's stamp)."""
    return {
        "job_id": spec.job_id,
        "spec_hash": spec.spec_hash,
        "job_spec": spec.to_json(),
        "testbed": spec.testbed,
        "sequence": spec.sequence,
        "knee_style": spec.knee_style,
        "initial_base_xy": np.asarray(spec.initial_base_xy, float),
        "seed": spec.seed,
        "plan_kind": "dynamic",
    }


def stage3_result(plan: Plan) -> Stage3Result:
    """A stored plan's states, torques, contact forces (as stored) and phases as a
    Stage-3 result (no passes): the start of a polish or a gap closure of it."""
    return Stage3Result(
        t=np.asarray(plan.t),
        xs=np.c_[plan.q, plan.v],
        us=np.asarray(plan.tau),
        forces={k: np.asarray(v) for k, v in plan.contact_forces.items()},
        phase_index=np.asarray(plan.phase_index),
        passes={},
    )


def assemble_plan(
    spec: JobSpec,
    guide: KinematicGuide,
    phases: tuple[Stage3Phase, ...],
    result: Stage3Result,
    report: FeasibilityReport,
    ctx: RobotContext,
    times: dict[str, float],
    iters: dict[str, int],
) -> Plan:
    """The dataset plan of a Stage-3 result and its independent verdict ``report``;
    contact forces are the check's (feet 6D, palms 3D), ``times`` [s] per stage."""
    nq = ctx.model.nq
    data = ctx.model.createData()
    com = np.array([pin.centerOfMass(ctx.model, data, x[:nq]) for x in result.xs])
    active, normals = contact_arrays(phases)
    forces = {}
    for ee in END_EFFECTORS:
        dim = 6 if ee in FOOT_FRAMES else 3
        f = report.forces.get(ee, np.zeros((len(result.us), 6)))
        forces[ee] = np.ascontiguousarray(f[:, :dim])
    feas = Feasibility(
        feasible=report.feasible,
        reason="" if report.feasible else report.reason,
        dynamics_defect=report.dynamics_defect,
        max_penetration=report.max_penetration,
        joint_limit_violation=report.joint_position_violation,
        torque_limit_violation=report.torque_violation,
        friction_cone_violation=report.cone_violation,
    )
    return Plan(
        **provenance(spec),
        t=result.t,
        q=result.xs[:, :nq],
        v=result.xs[:, nq:],
        tau=result.us,
        com=com,
        contact_forces=forces,
        phase_index=result.phase_index.astype(np.int16),
        active_contacts=active,
        contact_normals=normals,
        frame_refs={
            f: FrameReference(control_points=cp, segment_times=guide.segment_times)
            for f, cp in guide.control_points.items()
        },
        feasibility=feas,
        solve_times=times,
        solver_iterations=iters,
    )


def failed_plan(spec: JobSpec, tb: Testbed, seq: Sequence, reason: str, elapsed: float) -> Plan:
    """The record of a plan that failed before Stage 3 (``reason``; ``elapsed`` [s]):
    the start pose only, every metric NaN."""
    q0, _ = start_pose(tb, np.asarray(spec.initial_base_xy, float))
    n_ph = len(seq.phases)
    return Plan(
        **provenance(spec),
        t=np.array([0.0]),
        q=q0[None],
        v=np.zeros((1, len(q0) - 1)),
        tau=None,
        com=np.zeros((1, 3)),
        contact_forces=None,
        phase_index=np.zeros(1, np.int16),
        active_contacts=np.zeros((n_ph, len(END_EFFECTORS)), bool),
        contact_normals=np.zeros((n_ph, len(END_EFFECTORS), 3)),
        frame_refs={},
        feasibility=Feasibility(
            feasible=False,
            reason=reason,
            dynamics_defect=np.nan,
            max_penetration=np.nan,
            joint_limit_violation=np.nan,
            torque_limit_violation=np.nan,
            friction_cone_violation=np.nan,
        ),
        solve_times={"guide": elapsed},
        solver_iterations={},
    )
