"""The full pipeline (paper §IV-D): Stage 1 → Stage 2 → Stage 3 → the polish, timed per
stage, returning a `cwbp_gym.dataset.Plan` with its independently checked verdict."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence as SequenceOf
from dataclasses import dataclass

import numpy as np

from cwbp_gym.dataset import Plan
from cwbp_gym.errors import PlanInfeasible
from cwbp_gym.registry import Sequence, Testbed, load_sequence, load_testbed
from cwbp_planner.build.jobs import JobSpec, canonical_json
from cwbp_planner.guides.schedule import start_pose
from cwbp_planner.guides.types import KinematicGuide
from cwbp_planner.pipeline.assemble import assemble_plan, failed_plan
from cwbp_planner.pipeline.baselines import build_guide
from cwbp_planner.pipeline.config import PipelineConfig, pipeline_config
from cwbp_planner.stage3 import RobotContext, Stage3Config, Stage3Problem, solve_stage3
from cwbp_planner.stage3.csqp import Stage3Result
from cwbp_planner.stage3.feasibility import FeasibilityReport, violation
from cwbp_planner.stage3.gap_closure import close_plan
from cwbp_planner.stage3.polish import check_result, polish_plan, wants_polish
from cwbp_planner.stage3.problem import EnvironmentObstacle, Stage3Phase
from cwbp_planner.stage3.reference import schedule_reference
from cwbp_planner.stage3.testbed import environment_obstacles, ik_collisions, stage3_phases
from cwbp_planner.stage3.warm_start import check_source, solve_warm


@dataclass
class PipelineResult:
    """A plan, its independent check (None if it failed before Stage 3) and its guide."""

    plan: Plan
    report: FeasibilityReport | None
    guide: KinematicGuide | None


def job_spec(
    tb: Testbed, seq: Sequence, base_xy, cfg: PipelineConfig, trial: int = 0, warm_start: str = ""
) -> JobSpec:
    """The job spec of planning ``seq`` on ``tb`` from ``base_xy`` [m] with ``cfg`` (and
    ``warm_start``, `JobSpec.warm_start`): what ``build-dataset`` would run, so a plan made
    here has the same job id and seed."""
    return JobSpec(
        testbed=tb.name,
        sequence=seq.name,
        knee_style=seq.knee_style,
        trial=trial,
        initial_base_xy=tuple(float(v) for v in base_xy),
        planner_config=canonical_json(cfg.to_dict()),
        testbed_hash=tb.definition_hash,
        sequence_hash=seq.definition_hash,
        warm_start=warm_start,
    )


def plan(
    testbed: Testbed | str,
    sequence: Sequence | str,
    initial_base_xy,
    knee_style: str | None = None,
    config: PipelineConfig | str = "full",
    *,
    spec: JobSpec | None = None,
    warm_start: Plan | SequenceOf[Plan] | None = None,
    warm_fallback: bool = True,
) -> PipelineResult:
    """Plan ``sequence`` on ``testbed`` from ``initial_base_xy`` [m] (Stages 1-3, the
    polish and the gap closure) with ``config``: a configuration, or a Table I name
    (with the testbed's own settings, `config.TESTBED_SETTINGS`). ``spec``: the job spec
    it runs for (default: `job_spec` of the arguments), which gives the plan its id and
    provenance. ``warm_start``: a plan of the same sequence from another spawn, or a few
    (closest first); Stage 3 then starts from each in turn, retargeted to this spawn, until
    one ends feasible (`stage3.warm_start.solve_warm`), in place of its two passes; a plan
    they leave infeasible is planned from scratch as well and the closer to feasible of the
    two kept, unless ``warm_fallback`` is False.

    Never raises for an infeasible plan: the `Plan` carries the verdict and its reason."""
    tb = load_testbed(testbed) if isinstance(testbed, str) else testbed
    cfg = pipeline_config(config, tb.name) if isinstance(config, str) else config
    seq = load_sequence(sequence) if isinstance(sequence, str) else sequence
    if knee_style is not None and knee_style != seq.knee_style:
        seq = seq.with_knee_style(knee_style)
    base_xy = np.asarray(initial_base_xy, float)
    sources = (warm_start,) if isinstance(warm_start, Plan) else tuple(warm_start or ())
    # Plans given in memory have no dataset to name: "#JOB_ID,...".
    ref = f"#{','.join(p.job_id for p in sources)}" if sources else ""
    spec = spec or job_spec(tb, seq, base_xy, cfg, warm_start=ref)
    times: dict[str, float] = {}
    iters: dict[str, int] = {}
    t0 = time.perf_counter()
    try:
        guide = build_guide(tb, seq, base_xy, cfg)
    except PlanInfeasible as exc:
        elapsed = time.perf_counter() - t0
        return PipelineResult(failed_plan(spec, tb, seq, str(exc), elapsed), None, None)
    for stage, st in guide.stats.items():
        times[stage], iters[stage] = st.time, st.iterations
    q0, phases, obstacles = stage3_inputs(tb, seq, base_xy)
    ctx = RobotContext.build(obstacles, tb.joint_limits)
    s3 = cfg.stage3
    t1 = time.perf_counter()
    problem = stage3_problem(ctx, s3, q0, phases, guide, obstacles)
    if sources:
        candidates = []
        for source in sources:
            check_source(source, seq.name, seq.knee_style, problem.knot_times(s3.dt))
            candidates.append((source, stage3_inputs(tb, seq, source.initial_base_xy)[1]))
        result, report = solve_warm(ctx, problem, s3, candidates)
        if warm_fallback and not report.feasible:
            # The warm start only saves time: a plan it leaves infeasible is planned from
            # scratch as well, and the closer to feasible of the two is kept.
            result, report = keep_closer(
                (result, report), solve_from_scratch(ctx, problem, s3), prefix="warm_"
            )
    else:
        result, report = solve_from_scratch(ctx, problem, s3)
    times["stage3"] = time.perf_counter() - t1  # the passes, the polish, the gap closure
    for name, st in result.passes.items():
        iters[f"stage3_{name}"] = st.iterations
    return PipelineResult(
        assemble_plan(spec, guide, phases, result, report, ctx, times, iters), report, guide
    )


def solve_from_scratch(
    ctx: RobotContext, problem: Stage3Problem, s3: Stage3Config
) -> tuple[Stage3Result, FeasibilityReport]:
    """Stage 3 from the IK reference: both passes, the polish when the check rejects the
    plan by a little, the gap closure; the plan and its independent check."""
    result = solve_stage3(problem, s3, ctx)
    report = check_result(ctx, problem, result, s3)
    if wants_polish(report, s3):
        result, report = polish_plan(ctx, problem, s3, result, report)
    return close_plan(ctx, problem, s3, result, report)


def keep_closer(
    first: tuple[Stage3Result, FeasibilityReport],
    second: tuple[Stage3Result, FeasibilityReport],
    *,
    prefix: str,
) -> tuple[Stage3Result, FeasibilityReport]:
    """The attempt of the two closer to feasible (`feasibility.violation`; ``first`` on a
    tie), carrying the passes of both: ``first``'s renamed ``prefix + name`` (a name that
    already starts with ``prefix`` kept), the other attempt's marked ``rejected``."""
    (r1, rep1), (r2, rep2) = first, second
    keep_first = violation(rep1) <= violation(rep2)
    for st in (r2 if keep_first else r1).passes.values():
        st.rejected = True
    renamed = {(k if k.startswith(prefix) else prefix + k): v for k, v in r1.passes.items()}
    passes = {**renamed, **r2.passes}
    kept, rep = (r1, rep1) if keep_first else (r2, rep2)
    return dataclasses.replace(kept, passes=passes), rep


def stage3_inputs(
    tb: Testbed, seq: Sequence, base_xy
) -> tuple[np.ndarray, tuple[Stage3Phase, ...], tuple[EnvironmentObstacle, ...]]:
    """What Stage 3 plans ``seq`` on ``tb`` from ``base_xy`` [m] with: the start posture
    q0 (nq,), the contact phases moved with the spawn, and the testbed's obstacles."""
    q0, _ = start_pose(tb, base_xy)
    shift = np.array([*(np.asarray(base_xy, float) - np.asarray(tb.start.base_xy)), 0.0])
    return q0, stage3_phases(tb, seq, shift), environment_obstacles(tb)


def stage3_setup(
    tb: Testbed, seq: Sequence, base_xy, cfg: PipelineConfig, guide: KinematicGuide
) -> tuple[RobotContext, tuple[Stage3Phase, ...], Stage3Problem]:
    """The robot context (the testbed's obstacles and joint limits), the contact phases and
    the Stage-3 problem of planning ``seq`` on ``tb`` from ``base_xy`` [m] with ``guide``,
    as `plan` builds them."""
    q0, phases, obstacles = stage3_inputs(tb, seq, base_xy)
    ctx = RobotContext.build(obstacles, tb.joint_limits)
    return ctx, phases, stage3_problem(ctx, cfg.stage3, q0, phases, guide, obstacles)


def stage3_problem(ctx, s3: Stage3Config, q0, phases, guide, obstacles) -> Stage3Problem:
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
        nominal_weight=s3.ik_nominal_weight,
        pelvis_weight=s3.ik_pelvis_weight,
        pelvis_pitch_weight=s3.ik_pelvis_pitch_weight,
        free_weight=s3.ik_free_weight,
        best_start=s3.ik_key_starts == "best",
        method=s3.ik_method,
    )
    return Stage3Problem(
        phases=phases,
        x0=np.concatenate([q0, np.zeros(ctx.model.nv)]),
        frame_reference=guide.positions,
        state_reference=reference,
        obstacles=obstacles,
        tracked_frames=tuple(guide.control_points),
    )
