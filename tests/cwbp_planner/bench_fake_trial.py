"""A stand-in for `cwbp_planner.pipeline.benchmark.run_trial` in spawned trial processes: the
sequence name says what to do ("crash": die in native-code style, "raise": raise);
otherwise a feasible trial whose reason reports the process's solver threads."""

from __future__ import annotations

import os
from pathlib import Path

from cwbp_planner.pipeline.benchmark import Trial
from cwbp_planner.threads import solver_threads

FAKE_TRIAL = f"{Path(__file__).resolve()}:run_trial"


def run_trial(config: str, sequence: str, base_xy) -> Trial:
    if sequence == "crash":
        os._exit(6)
    if sequence == "raise":
        raise ValueError("no such spawn")
    reason = f"threads={solver_threads()}"
    return Trial(config, sequence, tuple(base_xy), True, reason, 1.0)
