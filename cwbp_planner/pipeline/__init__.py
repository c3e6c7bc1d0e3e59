"""The full pipeline of the paper (§IV-D, Table I): Stage 1 → Stage 2 → Stage 3 → the
polish, as one function `plan`, its configurations (`config`: the full pipeline and the
Table I ablations), the guide baselines (`baselines`), the plan record (`assemble`), the
``build-dataset`` plug-in (`job`: ``cwbp_planner.pipeline:run_job``) and the Table I
harness (`benchmark`)."""

from __future__ import annotations

from cwbp_planner.pipeline.config import (
    PIPELINE_CONFIGS,
    TESTBED_SETTINGS,
    PipelineConfig,
    pipeline_config,
)
from cwbp_planner.pipeline.job import describe_planner, dynamics_defect, run_job
from cwbp_planner.pipeline.plan import PipelineResult, job_spec, plan

__all__ = [
    "PIPELINE_CONFIGS",
    "TESTBED_SETTINGS",
    "PipelineConfig",
    "PipelineResult",
    "describe_planner",
    "dynamics_defect",
    "job_spec",
    "pipeline_config",
    "plan",
    "run_job",
]
