"""cwbp_planner: the three-stage whole-body planner (Bezier guides, DCOL self-collision
refinement, crocoddyl/CSQP dynamic plans) and the dataset builder.

Needs the `planner` extra: ``pip install 'cwbp[planner]'``.
"""

from __future__ import annotations

__all__: list[str] = []
