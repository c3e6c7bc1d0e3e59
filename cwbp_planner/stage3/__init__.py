"""Stage 3 (paper §IV-C/D): dynamically feasible whole-body plans with crocoddyl and
mim-solvers CSQP, in two passes (dynamics first, then hard collision constraints)."""

from __future__ import annotations

from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.problem import (
    EnvironmentObstacle,
    RobotContext,
    Stage3Phase,
    Stage3Problem,
    SurfaceContact,
)
from cwbp_planner.stage3.solve import Stage3Result, pair_distances, solve_stage3

__all__ = [
    "EnvironmentObstacle",
    "RobotContext",
    "Stage3Config",
    "Stage3Phase",
    "Stage3Problem",
    "Stage3Result",
    "SurfaceContact",
    "pair_distances",
    "solve_stage3",
]
