"""Solver threads per planner process.

crocoddyl parallelises a shooting problem's ``calc``/``calcDiff`` and CSQP's backward
passes over knots with OpenMP. Only problems without Python-derived models run threaded
(pass 1; pass 2's collision residual is Python), and once Python has created data for
such a model crocoddyl keeps every later problem of the process on one thread: in one
process only the first plan's pass 1 can be threaded (`tests/cwbp_planner/test_threads.py`).

Another thread count takes another floating-point path (a re-plan of a hole_step_on job
with two threads against its one-thread plan: q within 7e-9 after the same iterations),
and a plan of a few hundred SQP iterations can end elsewhere: obstructed_left_step's job
ac144713bad11134 planned with two threads and with one was feasible both times, with 67
and 50 polish iterations and joint positions up to 0.94 rad apart. So every planner
process runs one thread unless ``CWBP_SOLVER_THREADS`` says otherwise, and on one install
a plan is the same whichever executor, worker count or order ran it. The cost is small: one
process alone ran a pass-1 CSQP iteration of obstructed_left_step in 0.80 s on one thread
and 0.58 s on two (``benchmarks/bench_solver_threads.py --configs 1x1,1x2``), about 13 s
over pass 1's 60 iterations, the only threaded part of a plan; two processes at two
threads each, on two cores, are slower than at one (2.17 s against 1.60 s).
"""

from __future__ import annotations

import os

from cwbp_gym.errors import CwbpError

#: Environment variable with the OpenMP threads of each crocoddyl problem (an int >= 1).
THREADS_ENV = "CWBP_SOLVER_THREADS"


def solver_threads() -> int:
    """Threads for a crocoddyl shooting problem: ``$CWBP_SOLVER_THREADS``, else 1."""
    value = os.environ.get(THREADS_ENV, "").strip()
    if not value:
        return 1
    try:
        threads = int(value)
    except ValueError:
        threads = 0
    if threads < 1:
        raise CwbpError(f"{THREADS_ENV}={value!r}: expected a whole number of threads >= 1")
    return threads
