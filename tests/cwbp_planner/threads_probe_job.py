"""A job function for the executor tests that reports the worker's solver threads (as the
message of a deterministic error, so no plan needs to be built)."""

from __future__ import annotations

from pathlib import Path

from cwbp_planner.build.jobs import JobSpec
from cwbp_planner.threads import solver_threads

PROBE_JOB = f"{Path(__file__).resolve()}:run_job"


def run_job(spec: JobSpec):
    raise RuntimeError(f"threads={solver_threads()}")
