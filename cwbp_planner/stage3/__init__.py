"""Stage 3 (paper §IV-C/D): dynamically feasible whole-body plans with crocoddyl and
mim-solvers CSQP, in two passes (dynamics first, then hard collision constraints).

* `reference`: IK at the contact-sequence targets and the guides → the IK reference
  states (seed and x_reg target); `seed`: the seed torques;
* `problem`: the robot context and the per-knot action models (costs eq. 10,
  contacts, limits, collision constraints eq. 9 through `collision_residual`);
* `testbed`: a registry testbed and sequence as Stage-3 inputs;
* `solve`: pass 1 and the collision pass (`collision_pass`) over `csqp`'s plumbing;
* `polish`: the polish of a nearly feasible plan and the policy around it;
* `feasibility`: the independent check, with `tolerances`.
"""

from __future__ import annotations

from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.csqp import PassStats, Stage3Result
from cwbp_planner.stage3.problem import (
    EnvironmentObstacle,
    RobotContext,
    Stage3Phase,
    Stage3Problem,
    SurfaceContact,
)
from cwbp_planner.stage3.solve import solve_stage3

__all__ = [
    "EnvironmentObstacle",
    "PassStats",
    "RobotContext",
    "Stage3Config",
    "Stage3Phase",
    "Stage3Problem",
    "Stage3Result",
    "SurfaceContact",
    "solve_stage3",
]
