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


def pair_objects(geometry, pair_ids: Sequence[int]) -> list[tuple]:
    """The (first, second) geometry objects of collision pairs ``pair_ids`` of ``geometry``."""
    pairs = [geometry.collisionPairs[p] for p in pair_ids]
    return [(geometry.geometryObjects[p.first], geometry.geometryObjects[p.second]) for p in pairs]


def signed_distance_request() -> coal.DistanceRequest:
    request = coal.DistanceRequest()
    request.enable_signed_distance = True
    return request


def _distance(data, a, b, request: coal.DistanceRequest) -> coal.DistanceResult:
    """coal's signed distance of objects ``a``, ``b`` at the joint placements in ``data``."""
    result = coal.DistanceResult()
    oa = data.oMi[a.parentJoint] * a.placement
    ob = data.oMi[b.parentJoint] * b.placement
    coal.distance(a.geometry, oa, b.geometry, ob, request, result)
    return result


def _point_jacobian(model, data, joint: int, point: np.ndarray) -> np.ndarray:
    """Jacobian (3, nv) of a world point fixed to ``joint`` (zero for the universe)."""
    if joint == 0:
        return np.zeros((3, model.nv))
    jac = pin.getJointJacobian(model, data, joint, pin.LOCAL_WORLD_ALIGNED)
    return jac[:3] - _skew(point - data.oMi[joint].translation) @ jac[3:]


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
        self.objects = pair_objects(geometry, pair_ids)
        self.request = signed_distance_request()

    def createData(self, collector) -> ResidualDataCollisionDistances:
        return ResidualDataCollisionDistances(self, collector)

    def calc(self, data, x, u=None) -> None:
        for i, (a, b) in enumerate(self.objects):
            result = _distance(data.pinocchio, a, b, self.request)
            data.r[i] = result.min_distance
            data.witness[i, 0] = result.getNearestPoint1()
            data.witness[i, 1] = result.getNearestPoint2()
            data.normal[i] = result.normal

    def calcDiff(self, data, x, u=None) -> None:
        pdata = data.pinocchio
        for i, (a, b) in enumerate(self.objects):
            ja = _point_jacobian(self.model, pdata, a.parentJoint, data.witness[i, 0])
            jb = _point_jacobian(self.model, pdata, b.parentJoint, data.witness[i, 1])
            data.Rx[i, : self.model.nv] = data.normal[i] @ (jb - ja)


def signed_distances(model, data, geometry, q: np.ndarray, pair_ids: Sequence[int]) -> np.ndarray:
    """Signed distances [m] (len(pair_ids),) of collision pairs ``pair_ids`` of ``geometry``
    at configuration ``q`` (forward kinematics into ``data``)."""
    pin.forwardKinematics(model, data, q)
    objects = pair_objects(geometry, pair_ids)
    return distances_and_jacobians(model, data, objects, jacobians=False)[0]


def distances_and_jacobians(
    model, data, objects: Sequence[tuple], *, jacobians: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """Signed distances ``d`` (n,) [m] and ``∂d/∂q`` (n, nv) (None without ``jacobians``)
    of geometry-object pairs ``objects`` (`pair_objects`) at the configuration whose joint
    placements and Jacobians are in ``data`` (``pin.computeJointJacobians`` done)."""
    request = signed_distance_request()
    d = np.empty(len(objects))
    jac = np.zeros((len(objects), model.nv)) if jacobians else None
    for i, (a, b) in enumerate(objects):
        result = _distance(data, a, b, request)
        d[i] = result.min_distance
        if jacobians:
            ja = _point_jacobian(model, data, a.parentJoint, result.getNearestPoint1())
            jb = _point_jacobian(model, data, b.parentJoint, result.getNearestPoint2())
            jac[i] = result.normal @ (jb - ja)
    return d, jac
