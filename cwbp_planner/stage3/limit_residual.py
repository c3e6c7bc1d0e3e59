"""The joint-position residual of Stage 3's limit constraint, 27 rows instead of the full
state's 66.

`crocoddyl.ResidualModelState` gives the limit constraint one row per state component:
12 base rows with infinite bounds and 27 velocity rows that were never active on the
registry sequences, all of which CSQP's ADMM multiplies every QP iteration (its
constraint block per knot is dense, 93 x 93 with the torque rows). crocoddyl 3.2 has no
residual of a state subset, so this one is Python: a call costs microseconds, but it
makes crocoddyl run the problem on one thread (as the collision residual already does in
pass 2).
"""

from __future__ import annotations

import crocoddyl
import numpy as np


class ResidualModelJointPositions(crocoddyl.ResidualModelAbstract):
    """``r = q[7:]`` [rad], the actuated joints' positions of a free-flyer state."""

    def __init__(self, state: crocoddyl.StateMultibody, nu: int) -> None:
        super().__init__(state, state.nq - 7, nu, True, False, False)
        self.nj = state.nq - 7

    def calc(self, data, x, u=None) -> None:
        data.r[:] = x[7 : 7 + self.nj]

    def calcDiff(self, data, x, u=None) -> None:
        # ∂q_j/∂(tangent): the identity on the joints' velocity-space columns 6..6+nj.
        data.Rx[:, 6 : 6 + self.nj] = np.eye(self.nj)
