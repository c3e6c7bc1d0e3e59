"""How deep a held palm's hand box is in its surface: one row per corner of the box's palm
face, its signed height above the surface plane.

The palm frame is the centre of the hand box's palm face with the box's axes, z along the
box (`cwbp_gym.robot.collision_model.palm_pose`), so with the face near its surface the
box's deepest points are the face's four corners. For a surface through ``p*`` with
outward unit normal ``n`` and a corner at ``c`` in the palm frame (placement ``p``, ``R``),

    r = nᵀ (p + R c − p*),   ∂r/∂ν = nᵀ J_lin + ((R c) × n)ᵀ J_ang,

with the palm frame's Jacobian ``LOCAL_WORLD_ALIGNED``. Bounding ``r >= -depth`` bounds the
box's depth in the surface exactly, whatever the mix of the palm point's offset and its
tilt (the check measures the same box with coal). The residual is Python (crocoddyl 3.2 has
no projected frame translation; four corner frames with a translation residual each would
be twelve rows per palm, eight of them unbounded, in CSQP's dense per-knot block).
"""

from __future__ import annotations

import crocoddyl
import numpy as np
import pinocchio as pin

from cwbp_gym.robot.collision_model import REFINED_SET


def palm_face_corners(palm: str) -> np.ndarray:
    """The four corners (4, 3) [m] of the hand box's palm face, in the palm frame."""
    hx, hy, _ = REFINED_SET.by_name()[palm.replace("_palm", "_hand")].half
    return np.array([[sx * hx, sy * hy, 0.0] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)])


class ResidualDataPalmDepth(crocoddyl.ResidualDataAbstract):
    def __init__(self, model: ResidualModelPalmDepth, collector) -> None:
        super().__init__(model, collector)
        self.pinocchio = collector.pinocchio


class ResidualModelPalmDepth(crocoddyl.ResidualModelAbstract):
    """``r_i = nᵀ (p_i − p*)`` [m] (4,): the heights of palm frame ``frame_id``'s face
    corners ``corners`` (4, 3) above the plane through ``position`` (3,) [m] with unit
    normal ``normal`` (3,), out of the surface."""

    def __init__(
        self,
        state: crocoddyl.StateMultibody,
        frame_id: int,
        corners: np.ndarray,
        position: np.ndarray,
        normal: np.ndarray,
        nu: int,
    ) -> None:
        super().__init__(state, len(corners), nu, True, False, False)
        self.model = state.pinocchio
        self.frame_id = frame_id
        self.corners = np.asarray(corners, float)
        self.normal = np.asarray(normal, float) / np.linalg.norm(normal)
        self.offset = float(self.normal @ np.asarray(position, float))

    def createData(self, collector) -> ResidualDataPalmDepth:
        return ResidualDataPalmDepth(self, collector)

    def calc(self, data, x, u=None) -> None:
        placed = pin.updateFramePlacement(self.model, data.pinocchio, self.frame_id)
        points = placed.translation + self.corners @ placed.rotation.T  # (4, 3) world
        data.r[:] = points @ self.normal - self.offset

    def calcDiff(self, data, x, u=None) -> None:
        placed = data.pinocchio.oMf[self.frame_id]
        jac = pin.getFrameJacobian(
            self.model, data.pinocchio, self.frame_id, pin.LOCAL_WORLD_ALIGNED
        )  # (6, nv), kept current by the action model's calc
        levers = self.corners @ placed.rotation.T  # (4, 3) R c
        rows = self.normal @ jac[:3] + np.cross(levers, self.normal) @ jac[3:]  # (4, nv)
        data.Rx[:, : self.model.nv] = rows
