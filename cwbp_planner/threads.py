"""Solver threads per planner process.

crocoddyl parallelises a shooting problem's ``calc``/``calcDiff`` and CSQP's backward
passes over knots with OpenMP, by default on every CPU. Two planner processes on two
cores then run four spinning OpenMP threads: a pass-1 CSQP iteration took 2.17 s against
1.60 s with one thread each (``benchmarks/bench_solver_threads.py``). The process executor
gives each worker ``CPUs // workers`` threads through ``CWBP_SOLVER_THREADS``.

Only problems without Python-derived models run threaded (pass 1; pass 2's collision
residual is Python), and once Python has created data for such a model crocoddyl keeps
every later problem of the process on one thread: in one process only the first plan's
pass 1 is threaded (`tests/cwbp_planner/test_threads.py`).
"""

from __future__ import annotations

import os

from cwbp_gym.errors import CwbpError

#: Environment variable with the OpenMP threads of each crocoddyl problem (an int >= 1).
THREADS_ENV = "CWBP_SOLVER_THREADS"


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def solver_threads() -> int:
    """Threads for a crocoddyl shooting problem: ``$CWBP_SOLVER_THREADS``, else every CPU."""
    value = os.environ.get(THREADS_ENV, "").strip()
    if not value:
        return available_cpus()
    try:
        threads = int(value)
    except ValueError:
        threads = 0
    if threads < 1:
        raise CwbpError(f"{THREADS_ENV}={value!r}: expected a whole number of threads >= 1")
    return threads


def threads_per_worker(workers: int) -> int:
    """Solver threads for each of ``workers`` concurrent planner processes (>= 1)."""
    return max(1, available_cpus() // max(1, workers))
