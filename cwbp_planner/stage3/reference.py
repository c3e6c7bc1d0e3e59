"""Stage-3 initialisation (paper §IV-D): inverse kinematics at the contact-sequence
targets gives nominal joint configurations, interpolated into the IK reference states.

Key postures sit at the phase *boundaries*: the posture at boundary i holds the frames in
contact in phase i-1 or phase i on their targets (feet also at their surface
orientation: the lifting frame has not left, the landing one has arrived), places the
free frames at their guide positions, and puts the centre of mass over the feet that
support both phases (quasi-static balance at lift-off). Within
phase i the reference moves from boundary i to boundary i+1 through key postures at
interior times about ``sample_spacing`` apart (at least the midpoint), each solved from
the previous one (with only the midpoint of a 3 s phase the interpolation cut the swing
foot's corner through the sill the guide steps over), on a C¹ cubic Hermite curve on the
configuration manifold that comes to rest at every phase boundary. Every posture of the
curve is then moved onto its phase's contacts (`contact_projected`), and every IK draws
the joints weakly towards the standing posture.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pinocchio as pin

from cwbp_gym.robot import g1


@dataclass(frozen=True, kw_only=True)
class IKTask:
    """Targets of one IK solve. Positions [m] and rotations in the world frame."""

    positions: Mapping[str, np.ndarray]
    position_weights: Mapping[str, float]
    rotations: Mapping[str, np.ndarray]
    #: World directions (3,) of frames' z axes (a palm's normal along its surface's).
    normals: Mapping[str, np.ndarray] = field(default_factory=dict)
    com_xy: np.ndarray | None = None  # (2,) [m]
    com_weight: float = 10.0
    rotation_weight: float = 100.0  # [1/rad²]
    #: Joint positions (nq - 7,) [rad] the posture is drawn towards with
    #: ``nominal_weight`` [1/rad²] (None: no pull): the least-squares IK otherwise keeps
    #: whatever redundant posture its warm start drifted into.
    nominal: np.ndarray | None = None
    nominal_weight: float = 0.0
    #: World rotation (3, 3) the pelvis is drawn towards with ``pelvis_weight`` [1/rad²]
    #: (None: no pull; the held contacts and guides alone leave the pelvis's lean and
    #: heading to the warm start, and the hip yaw joints turn it up to ±157°).
    pelvis_rotation: np.ndarray | None = None
    pelvis_weight: float = 0.0
    #: Weight [1/rad²] of the pelvis's pitch about ``pelvis_rotation``'s y axis (forward
    #: lean) in that pull (None: ``pelvis_weight``, as its roll and heading).
    pelvis_pitch_weight: float | None = None


@dataclass(frozen=True, kw_only=True)
class IKCollisions:
    """Collision avoidance in IK: geometry pairs kept at ``d >= lower`` by a one-sided
    penalty (rows only for pairs below ``lower + buffer``)."""

    geometry: object  # pinocchio.GeometryModel
    pair_ids: tuple[int, ...]
    lower: np.ndarray  # (len(pair_ids),) [m]
    weight: float = 1e3  # [1/m²]
    buffer: float = 0.01  # [m]
    screen: float = 0.15  # pairs farther than this [m] when (re)screened are skipped

    def objects(self, idx) -> list[tuple]:
        """Geometry-object pairs of the pairs at positions ``idx`` of ``pair_ids``."""
        from cwbp_planner.stage3.collision_residual import pair_objects

        return pair_objects(self.geometry, [self.pair_ids[i] for i in idx])


def _collision_rows(model, data, col: IKCollisions, kept, objects, held: np.ndarray):
    """Penalty rows ``√w (∂d/∂q dq + min(d − target, 0))`` of the pairs at positions
    ``kept`` of ``col.pair_ids`` that are below their target or were in an earlier
    iteration of this solve (``held``, (len(pair_ids),) bool, updated in place): with rows
    only below the target, a full Gauss-Newton step pushed a pair out, its row went, and
    the next step pulled it back in (hole_step_on's hand box cycled between 8.4 cm inside
    its wall and 2.1 cm outside, two iterations apart, up to the iteration cap). A held
    pair outside its target keeps a zero residual: its row resists moving back in."""
    from cwbp_planner.stage3.collision_residual import distances_and_jacobians

    d, jac = distances_and_jacobians(model, data, objects)
    target = col.lower[kept] + col.buffer
    on = (d < target) | held[kept]
    held[kept[on]] = True
    w = np.sqrt(col.weight)
    return w * jac[on], w * np.minimum(d[on] - target[on], 0.0)


def _task_rows(
    model, data, q: np.ndarray, task: IKTask, ids, pelvis, *, exact: bool = False
) -> tuple[list, list, float]:
    """The rows ``(J (·, nv), e)`` of ``task`` at ``q`` (forward kinematics and joint
    Jacobians in ``data``), and the squared error of its pull towards ``task.nominal``.
    A rotation error ``log3(R R_target^T)`` has the Jacobian ``J_ω`` (exact at zero
    error; the damped loop's) or, with ``exact``, ``Jlog3(M) M^T J_ω``."""

    def rotation_rows(jac_w, m_err):
        return pin.Jlog3(m_err) @ m_err.T @ jac_w if exact else jac_w

    rows, errs = [], []
    for f, p in task.positions.items():
        w = np.sqrt(task.position_weights.get(f, 1.0))
        jac = pin.getFrameJacobian(model, data, ids[f], pin.LOCAL_WORLD_ALIGNED)[:3]
        rows.append(w * jac)
        errs.append(w * (data.oMf[ids[f]].translation - np.asarray(p)))
    for f, rot in task.rotations.items():
        jac = pin.getFrameJacobian(model, data, ids[f], pin.LOCAL_WORLD_ALIGNED)[3:]
        m_err = data.oMf[ids[f]].rotation @ np.asarray(rot).T
        w = np.sqrt(task.rotation_weight)
        rows.append(w * rotation_rows(jac, m_err))
        errs.append(w * pin.log3(m_err))
    for f, n in task.normals.items():
        # d(R e_z)/dt = ω × R e_z: the axis error's Jacobian is −[R e_z]× J_ω.
        jac = pin.getFrameJacobian(model, data, ids[f], pin.LOCAL_WORLD_ALIGNED)[3:]
        z = data.oMf[ids[f]].rotation[:, 2]
        w = np.sqrt(task.rotation_weight)
        rows.append(-w * pin.skew(z) @ jac)
        errs.append(w * (z - np.asarray(n)))
    if task.pelvis_rotation is not None and task.pelvis_weight > 0:
        jac = pin.getFrameJacobian(model, data, pelvis, pin.LOCAL_WORLD_ALIGNED)[3:]
        lateral = task.pelvis_rotation[:, 1]
        pitch = task.pelvis_pitch_weight
        pitch = task.pelvis_weight if pitch is None else pitch
        # √w on roll and heading, √w_pitch on the lean about the heading's lateral axis.
        w = np.sqrt(task.pelvis_weight) * np.eye(3) + (
            np.sqrt(pitch) - np.sqrt(task.pelvis_weight)
        ) * np.outer(lateral, lateral)
        m_err = data.oMf[pelvis].rotation @ task.pelvis_rotation.T
        rows.append(w @ rotation_rows(jac, m_err))
        errs.append(w @ pin.log3(m_err))
    pull = 0.0  # the nominal rows' squared error, left out of the returned residual
    if task.nominal is not None and task.nominal_weight > 0:
        w = np.sqrt(task.nominal_weight)
        rows.append(np.hstack([np.zeros((model.nv - 6, 6)), w * np.eye(model.nv - 6)]))
        errs.append(w * (q[7:] - np.asarray(task.nominal)))
        pull = float(errs[-1] @ errs[-1])
    if task.com_xy is not None:
        com = pin.centerOfMass(model, data, q)
        jcom = pin.jacobianCenterOfMass(model, data, q)
        w = np.sqrt(task.com_weight)
        rows.append(w * jcom[:2])
        errs.append(w * (com[:2] - task.com_xy))
    return rows, errs, pull


class TangentResidual:
    """The residual of `solve_ik_trf` as a function of the tangent ``z`` (nv,) at
    ``base`` (``q = base ⊕ z``): the task's rows (`_task_rows`) and, for the collision
    pairs ``kept`` (positions in ``collisions.pair_ids``), ``√w min(d − bound − buffer,
    0)``. ``evaluate(z)`` returns ``(e, ∂e/∂z, pull)`` (``pull``: the squared error of
    the pull towards ``task.nominal``), the last evaluation cached."""

    def __init__(self, model, base, task: IKTask, collisions: IKCollisions | None, kept):
        self.model, self.base, self.task = model, np.asarray(base, dtype=float), task
        self.data = model.createData()
        frames = {*task.positions, *task.rotations, *task.normals}
        self.ids = {f: model.getFrameId(f) for f in frames}
        self.pelvis = model.getFrameId(g1.ROOT_BODY)
        pairs = collisions is not None and len(kept) > 0
        self.objects = collisions.objects(kept) if pairs else []
        self.target = collisions.lower[kept] + collisions.buffer if pairs else None
        self.weight = np.sqrt(collisions.weight) if pairs else 0.0
        self._key, self._value = None, None

    def evaluate(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        from cwbp_planner.stage3.collision_residual import distances_and_jacobians

        key = np.asarray(z, dtype=float).tobytes()
        if key != self._key:
            model, data = self.model, self.data
            q = pin.integrate(model, self.base, z)
            pin.framesForwardKinematics(model, data, q)
            pin.computeJointJacobians(model, data, q)
            rows, errs, pull = _task_rows(
                model, data, q, self.task, self.ids, self.pelvis, exact=True
            )
            if len(self.objects):
                d, jd = distances_and_jacobians(model, data, self.objects)
                on = d < self.target
                errs.append(self.weight * np.minimum(d - self.target, 0.0))
                rows.append(self.weight * jd * on[:, None])
            tangent = pin.dIntegrate(model, self.base, z, pin.ArgumentPosition.ARG1)
            self._key = key
            self._value = (np.concatenate(errs), np.vstack(rows) @ tangent, pull)
        return self._value


def solve_ik_trf(
    model,
    q_init: np.ndarray,
    task: IKTask,
    *,
    evaluations: int = 100,
    collisions: IKCollisions | None = None,
    rounds: int = 3,
) -> tuple[np.ndarray, float]:
    """IK as bounded nonlinear least squares (scipy's trust-region reflective solver) of
    `TangentResidual` from ``q_init``, the joints within their limits as box bounds on
    the tangent. The collision pairs are those that start within ``collisions.screen``
    of their bound; a pair the solve carried below its bound from beyond the screen is
    added and the solve repeated from there, up to ``rounds`` times. Returns ``(q (nq,),
    residual norm)`` without the pull towards ``task.nominal``, as `solve_ik`. The
    damped loop stalls where this converges: the tilted stairs' 9 s key (four contacts,
    no collisions), from standing under the torso guide, 15-28 cm off against 0.0 cm."""
    from scipy.optimize import least_squares

    from cwbp_planner.stage3.collision_residual import signed_distances

    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    pairs = collisions is not None and len(collisions.pair_ids) > 0
    data = model.createData()

    def clearance(q):  # d − bound of every pair of ``collisions``
        d = signed_distances(model, data, collisions.geometry, q, collisions.pair_ids)
        return d - collisions.lower

    q = np.array(q_init, dtype=float)
    q[7:] = np.clip(q[7:], lo, hi)
    kept = np.flatnonzero(clearance(q) < collisions.screen) if pairs else np.zeros(0, int)
    for _ in range(rounds):
        residual = TangentResidual(model, q, task, collisions, kept)
        room = np.full(6, np.inf)
        sol = least_squares(
            lambda z, r=residual: r.evaluate(z)[0],
            np.zeros(model.nv),
            jac=lambda z, r=residual: r.evaluate(z)[1],
            bounds=(np.concatenate([-room, lo - q[7:]]), np.concatenate([room, hi - q[7:]])),
            method="trf",
            max_nfev=evaluations,
            ftol=1e-10,
            xtol=1e-10,
            gtol=1e-10,
        )
        err, _, pull = residual.evaluate(sol.x)
        q = pin.integrate(model, q, sol.x)
        q[7:] = np.clip(q[7:], lo, hi)
        if not pairs:
            break
        missed = np.setdiff1d(np.flatnonzero(clearance(q) < collisions.buffer), kept)
        if not len(missed):
            break
        kept = np.union1d(kept, missed)
    return q, float(np.sqrt(max(float(err @ err) - pull, 0.0)))


def solve_ik(
    model,
    q_init: np.ndarray,
    task: IKTask,
    *,
    iterations: int = 100,
    damping: float = 1e-3,
    posture_weight: float = 1e-2,
    tol: float = 1e-6,
    collisions: IKCollisions | None = None,
    method: Literal["dls", "trf"] = "dls",
) -> tuple[np.ndarray, float]:
    """IK within joint limits. Returns ``(q (nq,), residual norm)`` (the task's rows but
    the pull towards ``task.nominal``). ``method="trf"``: `solve_ik_trf` (``iterations``
    is its evaluation budget); else the damped least-squares loop below.

    Each iteration solves ``min Σ w_i ‖J_i dq + e_i‖² + posture_weight ‖dq_joints‖²
    + damping ‖dq‖²`` and clamps joints to their limits; with ``collisions``, the pairs
    closer than their bound add rows ``√w (∂d/∂q dq + d − bound)`` (`_collision_rows`). A
    step that raises the residual is halved from the last accepted iterate (each try
    counts as an iteration). Stops when the residual falls below ``tol`` or by less than
    1e-4 (relative) in an accepted step; returns the best accepted iterate.
    """
    if method == "trf":
        return solve_ik_trf(model, q_init, task, evaluations=iterations, collisions=collisions)
    data = model.createData()
    q = q_init.copy()
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    ids = {f: model.getFrameId(f) for f in {*task.positions, *task.rotations, *task.normals}}
    pelvis = model.getFrameId(g1.ROOT_BODY)
    best = None  # (q, step from it, residual norm, pull part, collision rows)
    scale = 1.0
    kept, objects = np.zeros(0, int), []
    held = np.zeros(len(collisions.pair_ids) if collisions is not None else 0, bool)
    for it in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data, q)
        rows, errs = [], []
        if collisions is not None and collisions.pair_ids:
            if it % 20 == 0:
                from cwbp_planner.stage3.collision_residual import distances_and_jacobians

                all_idx = np.arange(len(collisions.pair_ids))
                d, _ = distances_and_jacobians(
                    model, data, collisions.objects(all_idx), jacobians=False
                )
                kept = np.flatnonzero(d < collisions.lower + collisions.screen)
                objects = collisions.objects(kept)
            if len(kept):
                jr, er = _collision_rows(model, data, collisions, kept, objects, held)
                rows.append(jr)
                errs.append(er)
        task_rows, task_errs, pull = _task_rows(model, data, q, task, ids, pelvis)
        rows += task_rows
        errs += task_errs
        jac, err = np.vstack(rows), np.concatenate(errs)
        err_norm = float(np.linalg.norm(err))
        rows_set = (it // 20, int(held.sum()))  # which collision rows the residual has
        if best is not None and rows_set == best[4] and err_norm > best[2]:
            # The step raised the residual (signed distances are only piecewise smooth:
            # full steps cycled a hand in and out of the torso): back to the best iterate
            # with half the step.
            scale *= 0.5
            if scale < 1e-3:
                break
            q = _clamped(model, pin.integrate(model, best[0], scale * best[1]), lo, hi)
            continue
        stalled = (
            best is not None
            and rows_set == best[4]
            and it % 20 != 0
            and best[2] - err_norm < 1e-4 * err_norm
        )
        if err_norm < tol or stalled:
            best = (q, None, err_norm, pull, rows_set)
            break
        dq = _bounded_step(jac, err, q[7:] - lo[7:], hi[7:] - q[7:], damping, posture_weight)
        best, scale = (q.copy(), dq, err_norm, pull, rows_set), min(1.0, 2.0 * scale)
        q = _clamped(model, pin.integrate(model, q, scale * dq), lo, hi)
    if best is None:
        return q, np.inf
    return best[0], float(np.sqrt(max(best[2] ** 2 - best[3], 0.0)))


def _clamped(model, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``q`` with its joints clipped to their limits."""
    q[7:] = np.clip(q[7:], lo[7:], hi[7:])
    return q


def _bounded_step(
    jac: np.ndarray,
    err: np.ndarray,
    room_lo: np.ndarray,
    room_hi: np.ndarray,
    damping: float,
    posture_weight: float,
    max_step: float = 0.3,
) -> np.ndarray:
    """Damped Gauss-Newton step ``dq`` (nv,) with joints kept within their limits: a joint
    whose step would leave ``[-room_lo, room_hi]`` moves to the limit and is fixed, and the
    others are re-solved (a few active-set rounds; clamping alone stalls at limits). The
    step is scaled to at most ``max_step`` [rad or m] per coordinate."""
    nv = jac.shape[1]
    reg = np.full(nv, damping)
    reg[6:] += posture_weight
    dq = np.zeros(nv)
    free = np.ones(nv, bool)
    for _ in range(4):
        a = jac[:, free]
        rhs = err + jac[:, ~free] @ dq[~free]
        dq[free] = -np.linalg.solve(a.T @ a + np.diag(reg[free]), a.T @ rhs)
        joints = dq[6:]
        over = free[6:] & ((joints < -room_lo) | (joints > room_hi))
        if not over.any():
            break
        joints[over] = np.clip(joints[over], -room_lo[over], room_hi[over])
        free[6:][over] = False
    return dq * min(1.0, max_step / max(np.abs(dq).max(), 1e-12))


@dataclass(frozen=True, kw_only=True)
class BoundaryContacts:
    """Frames held at a phase boundary: {frame: (position (3,), rotation (3, 3))}."""

    held: Mapping[str, tuple[np.ndarray, np.ndarray]]
    #: The held feet the CoM goes over (None: every held foot).
    support: tuple[str, ...] | None = None

    def support_xy(self) -> np.ndarray | None:
        """Centroid (2,) [m] of the supporting feet (None when no foot supports)."""
        feet = [
            p
            for f, (p, _) in self.held.items()
            if f in g1.FOOT_FRAMES and (self.support is None or f in self.support)
        ]
        return np.mean(feet, axis=0)[:2] if feet else None

    def heading(self) -> np.ndarray | None:
        """Upright rotation (3, 3) at the mean heading of the held feet (None without one)."""
        x = sum(
            (np.asarray(r)[:, 0] for f, (_, r) in self.held.items() if f in g1.FOOT_FRAMES),
            np.zeros(3),
        )
        if np.hypot(x[0], x[1]) < 1e-9:
            return None
        yaw = np.arctan2(x[1], x[0])
        return pin.utils.rpyToMatrix(0.0, 0.0, yaw)


def boundary_posture(
    model,
    q_init: np.ndarray,
    contacts: BoundaryContacts,
    guide: Mapping[str, np.ndarray],
    *,
    free_weight: float = 1.0,
    torso_weight: float = 0.05,
    held_weight: float = 1e4,
    com_weight: float = 10.0,
    com_weight_braced: float = 1.0,
    nominal_weight: float = 0.0,
    pelvis_weight: float = 0.0,
    pelvis_pitch_weight: float | None = None,
    collisions: IKCollisions | None = None,
    method: Literal["dls", "trf"] = "dls",
) -> tuple[np.ndarray, float]:
    """IK posture at a phase boundary: held frames on target (feet at their surface's
    orientation, palms' normals along theirs), free frames at the guide, CoM over the
    held feet. Weights order the terms: held contacts (``held_weight``) over
    collision bounds (``IKCollisions.weight``) over CoM (``com_weight``;
    ``com_weight_braced`` while a palm or knee is held too: over a single foot the CoM
    term pulled the held contacts of the tilted stairs 10-12 cm off target, IK residual
    9.8 vs 0.2) over the guides, and the joints drawn towards the standing posture with
    ``nominal_weight`` [1/rad²]."""
    positions, weights, rotations, normals = {}, {}, {}, {}
    for f, p in guide.items():
        positions[f] = np.asarray(p)
        weights[f] = torso_weight if f == "torso" else free_weight
    for f, (p, rot) in contacts.held.items():
        positions[f], weights[f] = np.asarray(p), held_weight
        if f in g1.FOOT_FRAMES:
            rotations[f] = np.asarray(rot)
        elif f in g1.PALM_FRAMES:  # the hand box flush with the surface, any turn about it
            normals[f] = np.asarray(rot)[:, 2]
    task = IKTask(
        positions=positions,
        position_weights=weights,
        rotations=rotations,
        normals=normals,
        com_xy=contacts.support_xy(),
        com_weight=(
            com_weight if all(f in g1.FOOT_FRAMES for f in contacts.held) else com_weight_braced
        ),
        rotation_weight=held_weight,
        nominal=g1.standing_joint_positions(),
        nominal_weight=nominal_weight,
        pelvis_rotation=contacts.heading(),
        pelvis_weight=pelvis_weight,
        pelvis_pitch_weight=pelvis_pitch_weight,
    )
    return solve_ik(model, q_init, task, collisions=collisions, method=method)


def standing_under_guide(model, q: np.ndarray, guide: Mapping[str, np.ndarray]) -> np.ndarray:
    """The standing posture (nq,) upright with ``q``'s heading, its torso frame at the
    torso guide (at ``q``'s torso without one)."""
    out = np.array(q, dtype=float)
    out[7:] = g1.standing_joint_positions()
    heading = pin.Quaternion(np.asarray(q[3:7])).toRotationMatrix()
    yaw = np.arctan2(heading[1, 0], heading[0, 0])
    out[3:7] = [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
    data, torso = model.createData(), model.getFrameId("torso")
    if "torso" in guide:
        target = np.asarray(guide["torso"], dtype=float)
    else:
        pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
        target = data.oMf[torso].translation.copy()
    pin.framesForwardKinematics(model, data, out)
    out[:3] += target - data.oMf[torso].translation
    return out


def key_posture(
    model,
    q_init: np.ndarray,
    contacts: BoundaryContacts,
    guide: Mapping[str, np.ndarray],
    *,
    tolerance: float = 0.01,
    pelvis_weight: float = 0.0,
    best_start: bool = False,
    **kwargs,
) -> tuple[np.ndarray, float]:
    """`boundary_posture` warm-started from ``q_init``, then, while the posture leaves a
    held contact or a collision bound more than ``tolerance`` [m] off, solved again from
    the standing posture under the torso guide (`standing_under_guide`) and, with
    ``pelvis_weight`` > 0, both starts once more without the pelvis pull: the first
    posture within ``tolerance`` is kept, else the one with the smallest violation. The
    chain of warm starts can end on a branch that cannot hold the next key: hole_step_on's
    key at 9 s, from the one at 8.5 s, left the landing foot 6.2 cm off with the left
    thigh 12.5 cm into the sill; from standing, 2 mm and 0.3 cm.

    With ``best_start`` both starts are solved at each pelvis weight and the posture of
    least IK residual within ``tolerance`` is kept: a chained key that holds its contacts
    and bounds can still leave a swinging frame far from its guide (hole_step_over from
    (−0.040, +0.046): the right foot 38 and 47 cm behind it at 8.0 and 8.5 s, from
    standing 23 and 6 cm)."""
    col = kwargs.get("collisions")
    starts = (q_init, standing_under_guide(model, q_init, guide))
    weights = (pelvis_weight, 0.0) if pelvis_weight > 0 else (0.0,)
    best, kept = None, None
    for w in weights:
        for start in starts:
            q, err = boundary_posture(model, start, contacts, guide, pelvis_weight=w, **kwargs)
            violation = _key_violation(model, q, contacts, col)
            if violation <= tolerance:
                if not best_start:
                    return q, err
                if kept is None or err < kept[1]:
                    kept = (q, err)
            if best is None or violation < best[0]:
                best = (violation, q, err)
        if kept is not None:
            return kept
    return best[1], best[2]


def _key_violation(model, q: np.ndarray, contacts: BoundaryContacts, col) -> float:
    """`_posture_violation` of ``contacts.held`` at ``q``."""
    return _posture_violation(model, model.createData(), q, contacts.held, col)


def _posture_violation(model, data, q: np.ndarray, held, col) -> float:
    """Largest distance [m] of a frame of ``held`` from its target, or of a pair of
    ``col`` below its bound, at ``q``."""
    return max(_contact_offset(model, data, q, held), -_clearance(model, data, col, q))


def _contact_offset(model, data, q: np.ndarray, held) -> float:
    """Largest distance [m] of a frame of ``held`` ({frame: (target (3,), rotation)}) from
    its target at ``q`` (forward kinematics into ``data``)."""
    pin.framesForwardKinematics(model, data, q)
    return max(
        (
            float(np.linalg.norm(data.oMf[model.getFrameId(f)].translation - p))
            for f, (p, _) in held.items()
        ),
        default=0.0,
    )


def interpolated_reference(
    model,
    boundary_times: np.ndarray,
    postures: list[np.ndarray],
    *,
    rest: Sequence[bool] | None = None,
    smooth: bool = True,
) -> Callable[[float], np.ndarray]:
    """State reference x(t) (nq + nv,) through the key ``postures`` at ``boundary_times``.

    ``smooth``: a cubic Hermite curve in the tangent space of each segment's first key,
    with Catmull-Rom key velocities, zero at the ends and at keys flagged in ``rest``
    (phase boundaries, where contacts switch): velocities are continuous, so the seed's
    dynamics gaps and accelerations stay bounded (a constant-velocity interpolation jumps
    by several rad/s at every key). Otherwise geodesic at constant velocity per segment.
    The velocity is the curve's exact time derivative (``pinocchio.dIntegrate``)."""
    times = np.asarray(boundary_times, dtype=float)
    n = len(times)
    rest = [False] * n if rest is None else list(rest)
    vel = [np.zeros(model.nv) for _ in range(n)]
    if smooth:
        for i in range(1, n - 1):
            if not rest[i]:
                vel[i] = pin.difference(model, postures[i - 1], postures[i + 1]) / (
                    times[i + 1] - times[i - 1]
                )

    def reference(t: float) -> np.ndarray:
        i = _segment(times, t)
        span = times[i + 1] - times[i]
        s = float(np.clip((t - times[i]) / span, 0.0, 1.0))
        delta = pin.difference(model, postures[i], postures[i + 1])
        if not smooth:
            q = pin.interpolate(model, postures[i], postures[i + 1], s)
            return np.concatenate([q, delta / span])
        h10, h01, h11 = s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d10, d01, d11 = 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        step = h10 * span * vel[i] + h01 * delta + h11 * span * vel[i + 1]
        rate = d10 * vel[i] + d01 * delta / span + d11 * vel[i + 1]
        q = pin.integrate(model, postures[i], step)
        jac = pin.dIntegrate(model, postures[i], step, pin.ArgumentPosition.ARG1)
        return np.concatenate([q, jac @ rate])

    return reference


def _segment(times: Sequence[float], t: float) -> int:
    """Index ``i`` of the segment ``[times[i], times[i + 1]]`` holding ``t`` (clamped to the
    first and last)."""
    return int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))


def held_targets(contacts) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{frame: (target position (3,), surface rotation (3, 3))} of `SurfaceContact` ``contacts``."""
    return {c.frame: (np.asarray(c.position), np.asarray(c.rotation)) for c in contacts}


def contact_projected(
    model,
    reference: Callable[[float], np.ndarray],
    phases,
    *,
    interpolation_weight: float = 1.0,
    iterations: int = 50,
    tolerance: float = 1e-3,
    collisions: Callable[[float], IKCollisions] | None = None,
    collision_tolerance: float = 5e-3,
    keys: tuple[Sequence[float], Sequence[np.ndarray]] | None = None,
    method: Literal["dls", "trf"] = "dls",
) -> Callable[[float], np.ndarray]:
    """``reference`` with each posture moved onto the contacts of its phase: between two
    keys that hold a contact, an interpolation that also turns the base moves the
    contact off its target (11 cm for a foot of hole_step_on). The IK holds the phase's
    contacts (feet at their surface's orientation, palms' normals along theirs) and
    draws the joints towards the interpolated ones (``interpolation_weight`` [1/rad²]);
    the base is free. With ``collisions(t)``, it also keeps those pairs at their bounds:
    two collision-free keys 0.5 s apart were joined, once on their contacts, with the
    head 12 cm into hole_step_on's header. A posture whose contacts are all within
    ``tolerance`` [m] and whose pairs are no deeper than ``collision_tolerance`` [m]
    below their bounds is kept as interpolated. ``iterations`` of the IK: with 20,
    hole_step_on's head stayed 5 cm in the header at 8.76 s. With ``keys`` (times,
    postures) of the curve, a posture still off after that IK is solved again from the
    two keys about it and the one with the smallest violation kept: the geodesic between
    two clear keys put obstructed_right_step's shin 11 cm into the sill at 11.76 s, too
    deep for the IK from there. Velocities stay the interpolation's. Postures are cached
    by time."""
    from cwbp_planner.stage3.problem import phase_index

    cache: dict[float, np.ndarray] = {}
    nq, data = model.nq, model.createData()

    def projected(t: float) -> np.ndarray:
        key = round(float(t), 9)
        if key not in cache:
            x = np.array(reference(t), dtype=float)
            phase = phases[phase_index(phases, t)]
            held = held_targets(phase.contacts)
            positions = {f: p for f, (p, _) in held.items()}
            off = _contact_offset(model, data, x[:nq], held)
            col = collisions(t) if collisions is not None else None
            if off <= tolerance and _clearance(model, data, col, x[:nq]) >= -collision_tolerance:
                cache[key] = x
                return x.copy()
            task = IKTask(
                positions=positions,
                position_weights={f: 1e4 for f in held},
                rotations={f: r for f, (_, r) in held.items() if f in g1.FOOT_FRAMES},
                normals={f: r[:, 2] for f, (_, r) in held.items() if f in g1.PALM_FRAMES},
                rotation_weight=1e4,
                nominal=x[7:nq].copy(),
                nominal_weight=interpolation_weight,
            )
            q, _ = solve_ik(
                model, x[:nq], task, iterations=iterations, collisions=col, method=method
            )
            violation = _posture_violation(model, data, q, held, col)
            if keys is not None and violation > max(tolerance, collision_tolerance):
                i = _segment(keys[0], t)
                for start in (keys[1][i], keys[1][i + 1]):
                    retry, _ = solve_ik(
                        model, start, task, iterations=iterations, collisions=col, method=method
                    )
                    retry_violation = _posture_violation(model, data, retry, held, col)
                    if retry_violation < violation:
                        q, violation = retry, retry_violation
            x[:nq] = q
            cache[key] = x
        return cache[key].copy()

    return projected


def schedule_reference(
    model,
    q0: np.ndarray,
    phases,
    guide: Callable[[float], Mapping[str, np.ndarray]],
    *,
    sample_spacing: float = 0.5,
    collisions: Callable[[float], IKCollisions] | None = None,
    smooth: bool = True,
    refine_rounds: int = 3,
    refine_tolerance: float = 0.01,
    com_weight_braced: float = 1.0,
    nominal_weight: float = 0.0,
    pelvis_weight: float = 0.0,
    pelvis_pitch_weight: float | None = None,
    free_weight: float = 1.0,
    best_start: bool = False,
    method: Literal["dls", "trf"] = "dls",
) -> tuple[Callable[[float], np.ndarray], list[np.ndarray], float]:
    """IK reference of a contact schedule: key postures at every phase boundary (the
    contacts of both sides held, CoM over the shared feet) and at interior times of each
    phase about ``sample_spacing`` [s] apart (the phase's contacts held, CoM over its feet).

    ``phases``: sequence of `Stage3Phase`; ``collisions(t)``: the pairs to keep apart in
    the posture at time ``t`` [s] (None: collisions ignored). With collisions, up to
    ``refine_rounds`` rounds then check each segment between keys at 4 interior times and,
    where the curve comes more than ``refine_tolerance`` [m] inside a bound, add a key
    posture (collision-aware IK) at its worst time: two collision-free keys 0.5 s apart
    were joined through the other leg's shin by 9 cm (hole_step_on). ``free_weight``
    [1/m²]: the keys' pull of the free frames to their guides; ``best_start``: each key
    the least-residual posture of its starts (`key_posture`); ``method``: every IK's
    solver (`solve_ik`). Returns ``(x_ref(t),
    postures, worst IK residual)``; the first posture is ``q0``.
    """
    weights = dict(
        com_weight_braced=com_weight_braced,
        nominal_weight=nominal_weight,
        pelvis_weight=pelvis_weight,
        pelvis_pitch_weight=pelvis_pitch_weight,
        free_weight=free_weight,
        method=method,
    )
    times, postures, worst = [0.0], [np.asarray(q0, dtype=float)], 0.0
    rest = [True]
    start = 0.0
    for i, phase in enumerate(phases):
        held_now = held_targets(phase.contacts)
        samples = max(2, round(phase.duration / sample_spacing))
        for j in range(1, samples):
            t = start + phase.duration * j / samples
            q, err = key_posture(
                model,
                postures[-1],
                BoundaryContacts(held=held_now),
                guide(t),
                collisions=collisions(t) if collisions else None,
                best_start=best_start,
                **weights,
            )
            times.append(t), postures.append(q), rest.append(False)
            worst = max(worst, err)
        end = start + phase.duration
        # At the boundary every contact of both phases is on its target (the lifting
        # frame has not left, the landing one has arrived); the CoM over the feet the two
        # phases share.
        held, support = dict(held_now), None
        if i + 1 < len(phases):
            nxt = held_targets(phases[i + 1].contacts)
            support = tuple(f for f in nxt if f in held_now)
            held.update(nxt)
        q, err = key_posture(
            model,
            postures[-1],
            BoundaryContacts(held=held, support=support),
            guide(end),
            collisions=collisions(end) if collisions else None,
            best_start=best_start,
            **weights,
        )
        times.append(end), postures.append(q), rest.append(True)
        worst = max(worst, err)
        start = end
    for _ in range(refine_rounds if collisions else 0):
        reference = interpolated_reference(
            model, np.asarray(times), postures, rest=rest, smooth=smooth
        )
        added = _refine_keys(
            model, phases, guide, collisions, reference, times, refine_tolerance, weights
        )
        if not added:
            break
        for t, q, err in added:
            i = int(np.searchsorted(times, t))
            times.insert(i, t), postures.insert(i, q), rest.insert(i, False)
            worst = max(worst, err)
    reference = interpolated_reference(model, np.asarray(times), postures, rest=rest, smooth=smooth)
    projected = contact_projected(
        model, reference, phases, collisions=collisions, keys=(times, postures), method=method
    )
    return projected, postures, worst


def _clearance(model, data, col: IKCollisions | None, q: np.ndarray) -> float:
    """Smallest ``d - lower`` [m] over the pairs of ``col`` at configuration ``q`` (inf
    without pairs)."""
    from cwbp_planner.stage3.collision_residual import signed_distances

    if col is None or not col.pair_ids:
        return np.inf
    return float(np.min(signed_distances(model, data, col.geometry, q, col.pair_ids) - col.lower))


def _refine_keys(model, phases, guide, collisions, reference, times, tolerance, weights):
    """New key postures ``[(t, q, IK residual)]`` at the worst interior time of each
    segment whose interpolation violates a collision bound by more than ``tolerance``
    (``weights``: `boundary_posture`'s CoM, nominal and pelvis weights)."""
    from cwbp_planner.stage3.problem import phase_index

    data, nq, added = model.createData(), model.nq, []
    for a, b in itertools.pairwise(times):
        samples = [a + (b - a) * j / 5 for j in range(1, 5)]
        clear = [_clearance(model, data, collisions(t), reference(t)[:nq]) for t in samples]
        j = int(np.argmin(clear))
        if clear[j] >= -tolerance:
            continue
        t = samples[j]
        phase = phases[phase_index(phases, t)]
        held = held_targets(phase.contacts)
        q, err = boundary_posture(
            model,
            reference(t)[:nq],
            BoundaryContacts(held=held),
            guide(t),
            collisions=collisions(t),
            **weights,
        )
        added.append((t, q, err))
    return added
