"""The full pipeline (paper §IV-D): Stage 1 → Stage 2 → Stage 3, timed per stage, returning
a `cwbp_gym.dataset.Plan` with its independently checked verdict.

Configurations of Table I are `PIPELINE_CONFIGS` of the same pipeline:

* ``full`` — Stages 1, 2, 3 (both Stage-3 passes);
* ``no-knee`` — "spline avoid env w/o knee": guides without knee frames;
* ``lin-interp`` — "linear frame interpolation": frames move on straight lines between
  their contact targets and goals (no Stages 1-2);
* ``no-stage2`` — "w/o Stage 2": Stage-1 guides go straight to Stage 3;
* ``no-dyn-pass`` — "w/o dyn pass in Stage 3": the collision pass starts from the seed.

`run_job` / `describe_planner` plug the pipeline into ``cwbp-planner build-dataset``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin

from cwbp_gym.dataset import Feasibility, FrameReference, Plan
from cwbp_gym.errors import CwbpError, PlanInfeasible
from cwbp_gym.registry import FLOOR, Sequence, Testbed, load_sequence, load_testbed
from cwbp_gym.robot import g1
from cwbp_gym.robot.layout import END_EFFECTORS, dataset_layout
from cwbp_planner.feasibility import FeasibilityReport, check_plan
from cwbp_planner.guide import KinematicGuide
from cwbp_planner.initialisation import IKCollisions, schedule_reference
from cwbp_planner.schedule import frame_schedules, start_pose
from cwbp_planner.stage1 import FRAMES, GuideConfig
from cwbp_planner.stage3 import (
    EnvironmentObstacle,
    RobotContext,
    Stage3Config,
    Stage3Phase,
    Stage3Problem,
    SurfaceContact,
    solve_stage3,
)
from cwbp_planner.stage3.config import FILTER_SETTINGS
from cwbp_planner.stage3.problem import pair_allowances
from cwbp_planner.stage3.solve import (
    active_collision_pairs,
    collision_candidates,
    polish_stage3,
)
from cwbp_planner.tolerances import CONE_TOL, DEFECT_TOL, LIMIT_TOL, PENETRATION_TOL


@dataclass(frozen=True, kw_only=True)
class PipelineConfig:
    name: str = "full"
    guide: GuideConfig = field(default_factory=GuideConfig)
    stage3: Stage3Config = field(default_factory=Stage3Config)
    #: Stage-3 settings of a second attempt when the first plan fails the independent
    #: check (None: no retry); the more nearly feasible of the two is kept. The contact
    #: gains must match ``stage3``'s (``cwbp-planner validate`` recomputes the defects
    #: with the recorded ones).
    stage3_retry: Stage3Config | None = None
    linear_interpolation: bool = False

    def __post_init__(self) -> None:
        retry = self.stage3_retry
        if retry is not None and (
            tuple(retry.contact_gains) != tuple(self.stage3.contact_gains)
            or retry.dt != self.stage3.dt
        ):
            raise CwbpError(
                f"pipeline config {self.name!r}: stage3_retry must use stage3's contact gains "
                f"and dt ({self.stage3.contact_gains}, {self.stage3.dt} s), got "
                f"{retry.contact_gains}, {retry.dt} s"
            )

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self), default=str))


#: Every configuration plans Stage 3 once, with `FILTER_SETTINGS`, and polishes it
#: (`_polish`). A retry with the `Stage3Config` defaults (``stage3_retry``, still
#: available) rescued none of the 12 plans that needed it in the two benchmark runs in
#: this order (the 25-trial run: 9 retries, none feasible; the 5-trial run before it: 3,
#: none) and cost 230-730 s per failed plan.
_STAGE3 = FILTER_SETTINGS
PIPELINE_CONFIGS: dict[str, PipelineConfig] = {
    "full": PipelineConfig(stage3=_STAGE3),
    "no-knee": PipelineConfig(name="no-knee", guide=GuideConfig(use_knees=False), stage3=_STAGE3),
    "lin-interp": PipelineConfig(name="lin-interp", linear_interpolation=True, stage3=_STAGE3),
    "no-stage2": PipelineConfig(name="no-stage2", guide=GuideConfig(stage2=False), stage3=_STAGE3),
    "no-dyn-pass": PipelineConfig(
        name="no-dyn-pass", stage3=dataclasses.replace(_STAGE3, dynamic_pass=False)
    ),
}


def pipeline_config(name: str) -> PipelineConfig:
    try:
        return PIPELINE_CONFIGS[name]
    except KeyError:
        raise CwbpError(
            f"unknown pipeline config {name!r}; valid: {sorted(PIPELINE_CONFIGS)}"
        ) from None


def environment_obstacles(testbed: Testbed) -> tuple[EnvironmentObstacle, ...]:
    """The testbed's obstacles as coal convex shapes (the floor is a contact surface only)."""
    out = []
    for obs in testbed.obstacles:
        verts = coal.StdVec_Vec3s()
        for v in np.asarray(obs.vertices, float):
            verts.append(v)
        shape = coal.Convex.convexHull(verts, False, "")
        out.append(EnvironmentObstacle(name=obs.name, shape=shape, placement=pin.SE3.Identity()))
    return tuple(out)


def stage3_phases(
    testbed: Testbed, sequence: Sequence, shift: np.ndarray
) -> tuple[Stage3Phase, ...]:
    """Contact phases with world targets; start contacts move with the spawn ``shift`` [m]."""
    phases = []
    for phase in sequence.phases:
        contacts = []
        for c in phase.contacts:
            obstacle = testbed.surfaces[c.surface].obstacle
            contacts.append(
                SurfaceContact(
                    frame=c.frame,
                    position=np.asarray(c.position) + (shift if c.from_start else 0.0),
                    rotation=np.asarray(c.rotation),
                    mu=float(c.friction),
                    surface=c.surface,
                    obstacle="" if obstacle == FLOOR else obstacle,
                )
            )
        phases.append(Stage3Phase(duration=phase.duration, contacts=tuple(contacts)))
    return tuple(phases)


def ik_collisions(ctx: RobotContext, cfg: Stage3Config, phases) -> Callable[[float], IKCollisions]:
    """The collision pairs of the IK reference at time ``t`` [s]: Stage 3's self and
    environment pairs with their bounds (margin less the contact allowances)."""
    candidates = collision_candidates(ctx, cfg)

    def at(t: float) -> IKCollisions:
        allow = pair_allowances(ctx, phases, t)
        ids = tuple(p for p in candidates if allow.get(p, 0.0) < np.inf)
        lower = np.array([cfg.collision_margin - allow.get(p, 0.0) for p in ids])
        return IKCollisions(geometry=ctx.geometry, pair_ids=ids, lower=lower)

    return at


def linear_guide(testbed: Testbed, sequence: Sequence, base_xy) -> KinematicGuide:
    """The "linear frame interpolation" baseline: each frame on a straight line from its
    position at a phase's start to its target at the phase's end (degree-1 segments)."""
    schedules = frame_schedules(testbed, sequence, base_xy, FRAMES)
    times = np.concatenate([[0.0], np.cumsum([p.duration for p in sequence.phases])])
    cps = {
        f: np.stack(
            [
                np.stack([s.start_estimate[i], s.end_estimate[i]])
                for i in range(len(sequence.phases))
            ]
        )
        for f, s in schedules.items()
    }
    return KinematicGuide(
        control_points=cps,
        segment_times=times,
        regions={},
        phase_of_segment=np.arange(len(sequence.phases)),
    )


def build_guide(testbed, sequence, base_xy, cfg: PipelineConfig) -> KinematicGuide:
    if cfg.linear_interpolation:
        return linear_guide(testbed, sequence, base_xy)
    from cwbp_planner.guides import plan_guide

    return plan_guide(testbed, sequence, base_xy, cfg.guide)


@dataclass
class PipelineResult:
    plan: Plan
    report: FeasibilityReport | None
    guide: KinematicGuide | None


def plan(
    testbed: Testbed | str,
    sequence: Sequence | str,
    initial_base_xy,
    knee_style: str | None,
    config: PipelineConfig | str = "full",
) -> PipelineResult:
    """Plan ``sequence`` on ``testbed`` from ``initial_base_xy`` [m] (Stages 1-3).

    Never raises for an infeasible plan: the `Plan` carries the verdict and its reason."""
    cfg = pipeline_config(config) if isinstance(config, str) else config
    tb = load_testbed(testbed) if isinstance(testbed, str) else testbed
    seq = load_sequence(sequence) if isinstance(sequence, str) else sequence
    if knee_style is not None and knee_style != seq.knee_style:
        seq = seq.with_knee_style(knee_style)
    base_xy = np.asarray(initial_base_xy, float)
    times: dict[str, float] = {}
    iters: dict[str, int] = {}
    t0 = time.perf_counter()
    try:
        guide = build_guide(tb, seq, base_xy, cfg)
    except PlanInfeasible as exc:
        return PipelineResult(
            _failed_plan(tb, seq, base_xy, str(exc), time.perf_counter() - t0), None, None
        )
    for stage, st in guide.stats.items():
        times[stage], iters[stage] = st.time, st.iterations
    q0, _ = start_pose(tb, base_xy)
    shift = np.array([*(base_xy - np.asarray(tb.start.base_xy)), 0.0])
    phases = stage3_phases(tb, seq, shift)
    obstacles = environment_obstacles(tb)
    ctx = RobotContext.build(obstacles)
    attempts = [cfg.stage3] + ([cfg.stage3_retry] if cfg.stage3_retry is not None else [])
    best = None
    for n, s3 in enumerate(attempts, start=1):
        t1 = time.perf_counter()
        problem = _stage3_problem(ctx, s3, q0, phases, guide, obstacles)
        result = solve_stage3(problem, s3, ctx)
        report = _check(ctx, problem, result, s3)
        if _wants_polish(report, s3):
            result, report = _polish(ctx, problem, s3, result, report)
        prefix = "stage3" if n == 1 else f"stage3_attempt{n}"
        times[prefix] = time.perf_counter() - t1
        for name, st in result.passes.items():  # pass times are inside "stage3"
            iters[f"{prefix}_{name}"] = st.iterations
        if best is None or _violation(report) < _violation(best[1]):
            best = (result, report, n)
        if report.feasible:
            break
    result, report, kept = best
    if len(attempts) > 1:
        iters["stage3_kept_attempt"] = kept
    return PipelineResult(
        _plan_from(tb, seq, base_xy, guide, phases, result, report, ctx, times, iters),
        report,
        guide,
    )


def _polish(ctx, problem: Stage3Problem, s3: Stage3Config, result, report):
    """`polish_stage3` ``result``, then once more: from the same start with the pairs it
    ran into too when it ended deeper than ``polish_penetration`` (and than its start),
    or from its own end when it got better and is still worth a polish. Returns the best
    of ``result`` and the polishes by the independent check, its passes recording each
    polish ("polish", "polish2"; ``rejected`` unless kept)."""
    tried = []
    start, start_report, also = result, report, None
    for name in ("polish", "polish2"):
        polished = polish_stage3(problem, s3, ctx, start, also=also)
        stats = polished.passes.pop("polish")
        rep = _check(ctx, problem, polished, s3)
        tried.append((name, stats, polished, rep))
        if rep.max_penetration > max(s3.polish_penetration, start_report.max_penetration):
            also = active_collision_pairs(ctx, s3, problem, start.t, polished.xs)
        elif _violation(rep) < _violation(start_report) and _wants_polish(rep, s3):
            start, start_report, also = polished, rep, None
        else:
            break
    best_result, best_report = result, report
    for _, _, polished, rep in tried:
        if _violation(rep) < _violation(best_report):
            best_result, best_report = polished, rep
    for _name, stats, polished, _ in tried:
        stats.rejected = polished is not best_result
    passes = {**result.passes, **{name: stats for name, stats, _, _ in tried}}
    return dataclasses.replace(best_result, passes=passes), best_report


def _stage3_problem(ctx, s3: Stage3Config, q0, phases, guide, obstacles) -> Stage3Problem:
    """The Stage-3 problem: the IK reference (shaped by ``s3``) and the guides."""
    reference, _, _ = schedule_reference(
        ctx.model,
        q0,
        phases,
        guide.positions,
        collisions=ik_collisions(ctx, s3, phases) if s3.ik_collisions else None,
        smooth=s3.reference_smooth,
        refine_rounds=s3.reference_refine_rounds,
        com_weight_braced=s3.ik_com_weight_braced,
    )
    return Stage3Problem(
        phases=phases,
        x0=np.concatenate([q0, np.zeros(ctx.model.nv)]),
        frame_reference=guide.positions,
        state_reference=reference,
        obstacles=obstacles,
        tracked_frames=tuple(guide.control_points),
    )


def _check(ctx, problem: Stage3Problem, result, s3: Stage3Config) -> FeasibilityReport:
    """The independent feasibility check of a Stage-3 result."""
    return check_plan(
        ctx, problem, result.t, result.xs, result.us, kd=s3.contact_gains[1], dt=s3.dt
    )


def _wants_polish(report: FeasibilityReport, s3: Stage3Config) -> bool:
    """Whether an infeasible plan is worth `polish_stage3`: it misses by a little
    (``polish_below``) or is shallow enough (``polish_gate_penetration``) for the polish
    to pull its pairs out while it closes the gaps and limits."""
    if report.feasible or s3.polish_iters <= 0:
        return False
    return (
        _violation(report) <= s3.polish_below
        or report.max_penetration <= s3.polish_gate_penetration
    )


def _violation(report: FeasibilityReport) -> float:
    """How far a plan is from feasible: its worst violation over its tolerance (0 when
    feasible)."""
    if report.feasible:
        return 0.0
    return max(
        report.dynamics_defect / DEFECT_TOL,
        max(report.joint_position_violation, report.joint_velocity_violation) / LIMIT_TOL,
        report.torque_violation / LIMIT_TOL,
        report.cone_violation / CONE_TOL,
        report.max_penetration / PENETRATION_TOL,
        1.0 + 1e-9,
    )


def _contact_arrays(phases) -> tuple[np.ndarray, np.ndarray]:
    active = np.zeros((len(phases), len(END_EFFECTORS)), bool)
    normals = np.zeros((len(phases), len(END_EFFECTORS), 3))
    for i, p in enumerate(phases):
        for c in p.contacts:
            j = END_EFFECTORS.index(c.frame)
            active[i, j], normals[i, j] = True, np.asarray(c.rotation)[:, 2]
    return active, normals


def _provenance(tb, seq, base_xy) -> dict:
    """Plan fields known before planning (the build driver stamps the job-spec ones)."""
    return {
        "job_id": "0" * 16,
        "spec_hash": "",
        "job_spec": "{}",
        "testbed": tb.name,
        "sequence": seq.name,
        "knee_style": seq.knee_style,
        "initial_base_xy": np.asarray(base_xy, float),
        "seed": 0,
        "plan_kind": "dynamic",
    }


def _plan_from(tb, seq, base_xy, guide, phases, result, report, ctx, times, iters) -> Plan:
    nq = ctx.model.nq
    data = ctx.model.createData()
    com = np.array([pin.centerOfMass(ctx.model, data, x[:nq]) for x in result.xs])
    active, normals = _contact_arrays(phases)
    forces = {}
    for ee in END_EFFECTORS:
        dim = 6 if ee in g1.FOOT_FRAMES else 3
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
        **_provenance(tb, seq, base_xy),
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


def _failed_plan(tb, seq, base_xy, reason: str, elapsed: float) -> Plan:
    """A placeholder-free record of a plan that failed before Stage 3: the start pose only."""
    q0, _ = start_pose(tb, base_xy)
    n_ph = len(seq.phases)
    return Plan(
        **_provenance(tb, seq, base_xy),
        t=np.array([0.0]),
        q=q0[None],
        v=np.zeros((1, len(q0) - 1)),
        tau=None,
        com=np.zeros((1, 3)),
        contact_forces=None,
        phase_index=np.zeros(1, np.int16),
        active_contacts=np.zeros((n_ph, 4), bool),
        contact_normals=np.zeros((n_ph, 4, 3)),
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


# --- cwbp-planner build-dataset plug-in ------------------------------------------------


def describe_planner(config: str = "full"):
    from cwbp_planner.jobs import PlannerDescription

    return PlannerDescription(
        layout=dataset_layout(),
        robot_model_hash=g1.model_hash(),
        planner_config=pipeline_config(config).to_dict(),
    )


def run_job(spec) -> Plan:
    """Plan one job spec (`cwbp_planner.jobs.JobSpec`)."""
    name = json.loads(spec.planner_config).get("name", "full")
    return plan(spec.testbed, spec.sequence, spec.initial_base_xy, spec.knee_style, name).plan


def dynamics_defect(plan: Plan, meta) -> float:
    """``cwbp-planner validate`` hook: the plan's dynamics defect recomputed with the robot
    model (contact-constrained forward dynamics of `cwbp_planner.feasibility`)."""
    from cwbp_gym.robot.pinocchio_model import build_pinocchio_model
    from cwbp_planner.feasibility import contact_dynamics

    if plan.tau is None or len(plan.t) < 2:
        return float("nan")
    model = build_pinocchio_model()
    data = model.createData()
    gains = meta.planner_config.get("stage3", {}).get("contact_gains", [0.0, 50.0])
    kd, ees = float(gains[1]), meta.layout.end_effectors
    worst = 0.0
    for k in range(len(plan.t) - 1):
        dt = plan.t[k + 1] - plan.t[k]
        frames = [ee for j, ee in enumerate(ees) if plan.active_contacts[plan.phase_index[k], j]]
        a, _ = contact_dynamics(model, data, plan.q[k], plan.v[k], plan.tau[k], frames, kd)
        v_next = plan.v[k] + dt * a
        q_next = pin.integrate(model, plan.q[k], dt * v_next)
        err = np.concatenate([pin.difference(model, q_next, plan.q[k + 1]), plan.v[k + 1] - v_next])
        worst = max(worst, float(np.abs(err).max()))
    return worst
