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


def pair_objects(geometry, pair_ids: Sequence[int]) -> list[tuple]:
    """The (first, second) geometry objects of collision pairs ``pair_ids`` of ``geometry``."""
    pairs = [geometry.collisionPairs[p] for p in pair_ids]
    return [(geometry.geometryObjects[p.first], geometry.geometryObjects[p.second]) for p in pairs]


def signed_distance_request() -> coal.DistanceRequest:
    request = coal.DistanceRequest()
    request.enable_signed_distance = True
    return request


class PairSet:
    """A fixed list of geometry-object pairs, set up once for repeated distance queries:
    each object's placement is computed once per query (pairs share objects) and each pair
    has its own ``coal.ComputeDistance``; Jacobians are one NumPy expression over pairs."""

    def __init__(self, objects: Sequence[tuple]) -> None:
        index: dict[int, int] = {}
        self.geoms: list = []
        for a, b in objects:
            for g in (a, b):
                if id(g) not in index:
                    index[id(g)] = len(self.geoms)
                    self.geoms.append(g)
        self.sides = np.array([(index[id(a)], index[id(b)]) for a, b in objects], int).reshape(
            -1, 2
        )  # (n, 2): object index of A, B
        self.solvers = [coal.ComputeDistance(a.geometry, b.geometry) for a, b in objects]
        self.joints = np.array([[a.parentJoint, b.parentJoint] for a, b in objects], int)
        self.joints = self.joints.reshape(-1, 2)  # (n, 2)
        self.used_joints = sorted({int(j) for j in self.joints.ravel() if j != 0})
        self.request = signed_distance_request()

    def __len__(self) -> int:
        return len(self.solvers)

    def distances(self, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances (n,) [m], witness points (n, 2, 3) [m] on A and B and unit
        normals (n, 3) from A to B, at the joint placements in ``data``."""
        placements = [data.oMi[g.parentJoint] * g.placement for g in self.geoms]
        n = len(self.solvers)
        d, witness, normal = np.empty(n), np.empty((n, 2, 3)), np.empty((n, 3))
        for i, ((ia, ib), solver) in enumerate(zip(self.sides, self.solvers, strict=True)):
            result = coal.DistanceResult()
            solver(placements[ia], placements[ib], self.request, result)
            d[i] = result.min_distance
            witness[i, 0] = result.getNearestPoint1()
            witness[i, 1] = result.getNearestPoint2()
            normal[i] = result.normal
        return d, witness, normal

    def jacobians(self, model, data, witness: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """``∂d/∂q`` (n, nv) from the witness points and normals of `distances`, with the
        joint Jacobians in ``data`` (``pin.computeJointJacobians`` done)."""
        n = len(self.solvers)
        jac = np.zeros((model.njoints, 6, model.nv))
        origin = np.zeros((model.njoints, 3))
        for j in self.used_joints:  # the universe (0) keeps a zero Jacobian
            jac[j] = pin.getJointJacobian(model, data, j, pin.LOCAL_WORLD_ALIGNED)
            origin[j] = data.oMi[j].translation
        out = np.zeros((n, model.nv))
        for side, sign in ((1, 1.0), (0, -1.0)):
            joint = self.joints[:, side]
            lever = witness[:, side] - origin[joint]  # (n, 3)
            # nᵀ(J_lin − [r]ₓ J_ang) = nᵀ J_lin − (n × r)ᵀ J_ang
            out += sign * np.einsum("pi,pij->pj", normal, jac[joint, :3])
            out -= sign * np.einsum("pi,pij->pj", np.cross(normal, lever), jac[joint, 3:])
        return out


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
        self.pairs = PairSet(self.objects)

    def createData(self, collector) -> ResidualDataCollisionDistances:
        return ResidualDataCollisionDistances(self, collector)

    def calc(self, data, x, u=None) -> None:
        data.r[:], data.witness[:], data.normal[:] = self.pairs.distances(data.pinocchio)

    def calcDiff(self, data, x, u=None) -> None:
        rows = self.pairs.jacobians(self.model, data.pinocchio, data.witness, data.normal)
        rx = data.Rx  # a view; eigenpy hands a one-pair (1, ndx) Jacobian over as (ndx,)
        if rx.ndim == 1:
            rx[: self.model.nv] = rows[0]
        else:
            rx[:, : self.model.nv] = rows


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
    pairs = PairSet(objects)
    d, witness, normal = pairs.distances(data)
    return d, pairs.jacobians(model, data, witness, normal) if jacobians else None


def pair_distances(ctx, q: np.ndarray, pair_ids: Sequence[int]) -> np.ndarray:
    """Signed distances [m] (len(pair_ids),) of geometry pairs of the robot context
    ``ctx`` (`problem.RobotContext`) at configuration ``q``."""
    return signed_distances(ctx.model, ctx.model.createData(), ctx.geometry, q, pair_ids)
