"""The pipeline as a ``cwbp-planner build-dataset`` plug-in (`cwbp_planner.build.jobs`):
``describe_planner`` before any job, ``run_job`` per job spec, and the ``validate`` hook
that recomputes a stored plan's dynamics defect."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin

from cwbp_gym.dataset import DatasetMeta, Plan, iter_plans
from cwbp_gym.errors import PlanInfeasible
from cwbp_gym.robot import g1
from cwbp_gym.robot.layout import dataset_layout
from cwbp_planner.build.jobs import JobSpec, PlannerDescription, split_warm_start
from cwbp_planner.pipeline.config import TESTBED_SETTINGS, PipelineConfig, pipeline_config
from cwbp_planner.pipeline.plan import plan


def describe_planner(config: str = "full") -> PlannerDescription:
    """The dataset layout, robot model hash and configuration ``config`` (a Table I name)
    that every job spec of a build carries, and the testbeds' own settings over it
    (`TESTBED_SETTINGS`)."""
    return PlannerDescription(
        layout=dataset_layout(),
        robot_model_hash=g1.model_hash(),
        planner_config=pipeline_config(config).to_dict(),
        testbed_settings=TESTBED_SETTINGS,
    )


def run_job(spec: JobSpec) -> Plan:
    """Plan one job spec with the whole configuration it carries (an unknown key in it is
    a `CwbpError`). A job whose guides fail (no trajectory to store) raises
    `PlanInfeasible` with the planner's reason, which the build records as the job's
    failure. A spec with a ``warm_start`` starts Stage 3 from that plan (`plan`), planned
    from scratch as well when it ends infeasible unless the spec is ``warm_only``."""
    cfg = PipelineConfig.from_dict(json.loads(spec.planner_config))
    source = None
    if spec.warm_start:
        dataset, job_ids = split_warm_start(spec.warm_start)
        by_id = {p.job_id: p for p in iter_plans(dataset, list(job_ids))}
        source = [by_id[j] for j in job_ids]  # closest first, as the spec lists them
    result = plan(
        spec.testbed,
        spec.sequence,
        spec.initial_base_xy,
        spec.knee_style,
        cfg,
        spec=spec,
        warm_start=source,
        warm_fallback=not spec.warm_only,
    )
    if result.report is None:
        raise PlanInfeasible(result.plan.feasibility.reason)
    return result.plan


def _plan_config(plan: Plan, meta: DatasetMeta) -> dict:
    """The planner configuration a plan was made with: its job spec's (a merged file's
    meta keeps its sources' configurations side by side), else the dataset's."""
    config = plan.spec.get("planner_config")  # a table (JobSpec.to_json)
    return config if isinstance(config, dict) else dict(meta.planner_config)


def dynamics_defect(plan: Plan, meta: DatasetMeta) -> float:
    """``cwbp-planner validate`` hook: the plan's dynamics defect recomputed with the robot
    model (contact-constrained forward dynamics of `cwbp_planner.stage3.feasibility`,
    with the Baumgarte gains the plan was made with; a position gain holds each contact
    to its target, which comes from the plan's sequence in the registry)."""
    from cwbp_gym.registry import load_sequence, load_testbed
    from cwbp_gym.robot.pinocchio_model import build_pinocchio_model
    from cwbp_planner.stage3.feasibility import contact_dynamics
    from cwbp_planner.stage3.problem import SurfaceContact
    from cwbp_planner.stage3.testbed import stage3_phases

    if plan.tau is None or len(plan.t) < 2:
        return float("nan")
    model = build_pinocchio_model()
    data = model.createData()
    gains = _plan_config(plan, meta).get("stage3", {}).get("contact_gains", [0.0, 50.0])
    gains = (float(gains[0]), float(gains[1]))
    if gains[0]:
        seq = load_sequence(plan.sequence)
        tb = load_testbed(seq.testbed)
        shift = np.r_[np.asarray(plan.initial_base_xy) - np.asarray(tb.start.base_xy), 0.0]
        held = [p.contacts for p in stage3_phases(tb, seq, shift)]
    else:  # no position gain: only which frames hold a contact matters, not where
        ees = meta.layout.end_effectors
        held = [
            tuple(
                SurfaceContact(frame=ee, position=np.zeros(3), rotation=np.eye(3), mu=0.0)
                for j, ee in enumerate(ees)
                if row[j]
            )
            for row in plan.active_contacts
        ]
    worst = 0.0
    for k in range(len(plan.t) - 1):
        dt = plan.t[k + 1] - plan.t[k]
        contacts = held[plan.phase_index[k]]
        a, _ = contact_dynamics(model, data, plan.q[k], plan.v[k], plan.tau[k], contacts, gains)
        v_next = plan.v[k] + dt * a
        q_next = pin.integrate(model, plan.q[k], dt * v_next)
        err = np.concatenate([pin.difference(model, q_next, plan.q[k + 1]), plan.v[k + 1] - v_next])
        worst = max(worst, float(np.abs(err).max()))
    return worst
