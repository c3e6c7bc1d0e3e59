"""Signed-distance collision residual with witness-point Jacobians (paper eq. 9).

For a pair (A, B) with coal's signed distance ``d`` (negative in penetration), witness
points ``w_A``, ``w_B`` and unit normal ``n`` from A to B,

    ∂d/∂q = nᵀ (∂w_B/∂q − ∂w_A/∂q),   ∂w/∂q = J_lin(joint) − [w − p_joint]ₓ J_ang(joint),

with the joint Jacobians expressed ``LOCAL_WORLD_ALIGNED``. (For d > 0, n = (w_B − w_A)/d:
this is the paper's σ/d (w_B − w_A)ᵀ(∂w_B/∂q − ∂w_A/∂q).)

One residual holds all the pairs constrained at a knot (``nr = len(pairs)``), so a knot
costs one Python call. ``colmpc.ResidualDistanceCollision`` would do the same per pair, but
the colmpc 0.4.0 wheel raises ``MemoryError`` on construction next to pin 4.0.0.
"""

from __future__ import annotations

from collections.abc import Sequence

import coal
import crocoddyl
import numpy as np
import pinocchio as pin


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class ResidualDataCollisionDistances(crocoddyl.ResidualDataAbstract):
    def __init__(self, model: ResidualModelCollisionDistances, collector) -> None:
        super().__init__(model, collector)
        self.pinocchio = collector.pinocchio
        self.witness = np.zeros((model.nr, 2, 3))  # (pairs, A/B, xyz) [m]
        self.normal = np.zeros((model.nr, 3))


class ResidualModelCollisionDistances(crocoddyl.ResidualModelAbstract):
    """Residual ``r_i = d(A_i, B_i)`` [m] for geometry pairs ``pair_ids`` of ``geometry``."""

    def __init__(self, state, nu: int, geometry, pair_ids: Sequence[int]) -> None:
        super().__init__(state, len(pair_ids), nu, True, False, False)
        self.geometry = geometry
        self.model = state.pinocchio
        pairs = [geometry.collisionPairs[p] for p in pair_ids]
        self.objects = [
            (geometry.geometryObjects[p.first], geometry.geometryObjects[p.second]) for p in pairs
        ]
        self.request = coal.DistanceRequest()
        self.request.enable_signed_distance = True

    def createData(self, collector) -> ResidualDataCollisionDistances:
        return ResidualDataCollisionDistances(self, collector)

    def calc(self, data, x, u=None) -> None:
        pdata = data.pinocchio
        for i, (a, b) in enumerate(self.objects):
            oa = pdata.oMi[a.parentJoint] * a.placement
            ob = pdata.oMi[b.parentJoint] * b.placement
            result = coal.DistanceResult()
            coal.distance(a.geometry, oa, b.geometry, ob, self.request, result)
            data.r[i] = result.min_distance
            data.witness[i, 0] = result.getNearestPoint1()
            data.witness[i, 1] = result.getNearestPoint2()
            data.normal[i] = result.normal

    def _point_jacobian(self, pdata, joint: int, point: np.ndarray) -> np.ndarray:
        if joint == 0:
            return np.zeros((3, self.model.nv))
        jac = pin.getJointJacobian(self.model, pdata, joint, pin.LOCAL_WORLD_ALIGNED)
        return jac[:3] - _skew(point - pdata.oMi[joint].translation) @ jac[3:]

    def calcDiff(self, data, x, u=None) -> None:
        pdata = data.pinocchio
        for i, (a, b) in enumerate(self.objects):
            ja = self._point_jacobian(pdata, a.parentJoint, data.witness[i, 0])
            jb = self._point_jacobian(pdata, b.parentJoint, data.witness[i, 1])
            data.Rx[i, : self.model.nv] = data.normal[i] @ (jb - ja)


def distances_and_jacobians(
    model, data, geometry, objects: Sequence[tuple], request: coal.DistanceRequest | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distances ``d`` (n,) [m] and ``∂d/∂q`` (n, nv) of geometry-object pairs
    ``objects`` at the configuration whose joint placements and Jacobians are in ``data``
    (``pin.computeJointJacobians`` done)."""
    if request is None:
        request = coal.DistanceRequest()
        request.enable_signed_distance = True
    d = np.empty(len(objects))
    jac = np.zeros((len(objects), model.nv))
    for i, (a, b) in enumerate(objects):
        oa = data.oMi[a.parentJoint] * a.placement
        ob = data.oMi[b.parentJoint] * b.placement
        result = coal.DistanceResult()
        coal.distance(a.geometry, oa, b.geometry, ob, request, result)
        d[i] = result.min_distance
        wa, wb, n = result.getNearestPoint1(), result.getNearestPoint2(), result.normal
        for sign, obj, w in ((-1.0, a, wa), (1.0, b, wb)):
            if obj.parentJoint == 0:
                continue
            j = pin.getJointJacobian(model, data, obj.parentJoint, pin.LOCAL_WORLD_ALIGNED)
            pj = j[:3] - _skew(w - data.oMi[obj.parentJoint].translation) @ j[3:]
            jac[i] += sign * (n @ pj)
    return d, jac
