"""cwbp_planner: the three-stage whole-body planner (Bezier guides, DCOL self-collision
refinement, crocoddyl/CSQP dynamic plans) and the dataset builder.

Needs the `planner` extra: ``pip install 'cwbp[planner]'``.
"""

from __future__ import annotations

import os as _os

# Eigen in crocoddyl/mim-solvers parallelises its small (nv x nv) products with OpenMP;
# the threads spin-wait, and on a loaded machine (or one worker per core in
# build-dataset) that made one Stage-3 iteration many times slower. One thread per
# process unless the user asks otherwise (read when libgomp loads, so set it first).
_os.environ.setdefault("OMP_NUM_THREADS", "1")

__all__: list[str] = []
