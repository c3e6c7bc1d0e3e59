"""Solver threads: one per planner process unless CWBP_SOLVER_THREADS says otherwise, the
same in every executor worker whatever their number, applied to the crocoddyl problems
Stage 3 builds."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cwbp_gym.errors import CwbpError
from cwbp_planner.build.executors import ProcessExecutor
from cwbp_planner.build.jobs import Target, expand_jobs
from cwbp_planner.threads import THREADS_ENV, solver_threads


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


probe = _module("threads_probe_job")
fake = _module("build_fake_job")


def test_solver_threads_from_the_environment(monkeypatch):
    monkeypatch.delenv(THREADS_ENV, raising=False)
    assert solver_threads() == 1
    monkeypatch.setenv(THREADS_ENV, "3")
    assert solver_threads() == 3
    for bad in ("0", "-1", "two"):
        monkeypatch.setenv(THREADS_ENV, bad)
        with pytest.raises(CwbpError, match=THREADS_ENV):
            solver_threads()


def _worker_threads(workers: int) -> set[str]:
    specs = expand_jobs([Target.from_dict(fake.TARGETS[0])], trials=2, planner_config={})
    ex = ProcessExecutor(workers=workers, job_timeout=60, max_retries=0)
    return {o.message for o in ex.run(specs, probe.PROBE_JOB)}


def test_process_workers_run_one_thread_whatever_their_number(monkeypatch):
    """A job's plan must not depend on how many workers shared the machine."""
    monkeypatch.delenv(THREADS_ENV, raising=False)
    assert _worker_threads(1) == _worker_threads(2) == {"RuntimeError: threads=1"}
    monkeypatch.setenv(THREADS_ENV, "3")  # the user's setting wins
    assert _worker_threads(1) == _worker_threads(2) == {"RuntimeError: threads=3"}


_PROBE = """
import importlib.util
spec = importlib.util.spec_from_file_location("fg", {path!r})
fg = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fg)
from cwbp_planner.stage3 import RobotContext
from cwbp_planner.stage3.csqp import build_shooting_problem
ctx = RobotContext.build()
problem = fg.problem(ctx, ik_collisions=False)
ts = problem.knot_times(fg.CFG.dt)
before = build_shooting_problem(ctx, fg.CFG, problem, ts).nthreads
pass2 = build_shooting_problem(ctx, fg.CFG, problem, ts, [ctx.self_pairs[:1]] * len(ts))
pass2.runningModels[0].createData()  # as the plan's force and feasibility read-outs do
after = build_shooting_problem(ctx, fg.CFG, problem, ts).nthreads
print(before, after)
"""


@pytest.mark.parametrize("threads", [1, 2])
def test_pass_one_problems_run_the_configured_threads_until_a_python_residual(threads):
    """A fresh process's pass-1 problem runs CWBP_SOLVER_THREADS; once Python creates the
    data of a model holding a Python-derived residual (pass 2's collision residual),
    crocoddyl runs every later problem of the process on one thread."""
    pytest.importorskip("crocoddyl")
    path = Path(__file__).parent / "stage3" / "flat_ground.py"
    out = subprocess.run(
        [sys.executable, "-c", _PROBE.format(path=str(path))],
        env={**os.environ, THREADS_ENV: str(threads)},
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    assert out.stdout.split() == [str(threads), "1"]
