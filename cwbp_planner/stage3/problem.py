"""Stage 3 inputs and the crocoddyl optimal control problem (paper §IV-C, eq. 2, 9, 10).

One action model per knot, contact-phase dependent:
``DifferentialActionModelContactFwdDynamics`` with 6D foot contacts and 3D palm/knee
contacts on the scheduled surfaces, Euler-integrated at ``config.dt``. Costs (eq. 10):
frame tracking of the Stage-2 guides (non-contact frames), foot orientation towards the
next contact surface, state regularisation to the IK reference, torque regularisation.
Constraints (``ConstraintModelManager``, hard in CSQP): joint position and velocity
limits, torque limits, optional hard friction cones, and — in pass 2 — signed-distance
collision constraints ``d(A, B) >= margin`` (eq. 9, `collision_residual`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import crocoddyl
import numpy as np
import pinocchio as pin

from cwbp_gym.robot import g1
from cwbp_gym.robot.collision_model import REFINED_SET
from cwbp_planner.stage3.collision_residual import ResidualModelCollisionDistances
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.limit_residual import ResidualModelJointPositions

FOOT_HALF_SIZE = tuple(REFINED_SET.by_name()["left_foot"].half[:2])  # [m] support rectangle


@dataclass(frozen=True, kw_only=True)
class SurfaceContact:
    """A planning frame held on a contact surface during a phase.

    ``rotation`` (3, 3) is the surface frame in the world, its third column the surface
    normal; feet (6D contacts) are held at this orientation.
    """

    frame: str
    position: np.ndarray  # (3,) [m], world
    rotation: np.ndarray  # (3, 3)
    mu: float
    surface: str = ""  # the surface's name (its obstacle is exempt from collisions)
    obstacle: str = ""  # the obstacle carrying the surface ("" for the floor)


@dataclass(frozen=True, kw_only=True)
class Stage3Phase:
    duration: float  # [s]
    contacts: tuple[SurfaceContact, ...]


@dataclass(frozen=True, kw_only=True)
class EnvironmentObstacle:
    """A convex obstacle for collision constraints: a coal shape at a world placement."""

    name: str
    shape: object  # coal.CollisionGeometry
    placement: object  # pinocchio.SE3


@dataclass(frozen=True, kw_only=True)
class Stage3Problem:
    """Everything Stage 3 needs: the contact schedule, the guides and the IK reference."""

    phases: tuple[Stage3Phase, ...]
    x0: np.ndarray  # (nq + nv,) Pinocchio state
    #: Guide positions of the planning frames at time t [s]: {frame: (3,)}.
    frame_reference: Callable[[float], dict[str, np.ndarray]]
    #: IK reference state (nq + nv,) at time t [s].
    state_reference: Callable[[float], np.ndarray]
    obstacles: tuple[EnvironmentObstacle, ...] = ()
    #: Frames tracked by the guides (default: all planning frames).
    tracked_frames: tuple[str, ...] = tuple(g1.PLANNING_FRAMES)

    @property
    def duration(self) -> float:
        return float(sum(p.duration for p in self.phases))

    def knot_times(self, dt: float) -> np.ndarray:
        """Knot times (N + 1,) [s] on a grid of ``dt`` covering the schedule."""
        n = max(1, round(self.duration / dt))
        return np.arange(n + 1) * dt

    def seed_states(self, ts: np.ndarray) -> list[np.ndarray]:
        """The IK reference states (nq + nv,) at knot times ``ts`` [s], the first the
        problem's start ``x0``: the states every pass starts from."""
        xs = [np.asarray(self.state_reference(t), dtype=float) for t in ts]
        xs[0] = np.asarray(self.x0, dtype=float)
        return xs

    def phase_at(self, t: float) -> int:
        """Index of the phase active at time ``t`` [s] (the last one at the end)."""
        return phase_index(self.phases, t)


def phase_index(phases: Sequence[Stage3Phase], t: float) -> int:
    """Index of the phase of ``phases`` active at time ``t`` [s] (the last one at the end)."""
    ends = np.cumsum([p.duration for p in phases])
    return int(min(np.searchsorted(ends, t + 1e-9, side="right"), len(phases) - 1))


@dataclass
class RobotContext:
    """Pinocchio model, crocoddyl state/actuation and the collision geometry model."""

    model: object
    state: object
    actuation: object
    geometry: object  # pinocchio.GeometryModel: refined robot set + obstacles
    self_pairs: list[int] = field(default_factory=list)
    env_pairs: list[tuple[int, str, str]] = field(default_factory=list)  # (pair id, prim, obst)

    @classmethod
    def build(
        cls,
        obstacles: Sequence[EnvironmentObstacle] = (),
        joint_limits: Mapping[str, tuple[float, float]] | None = None,
    ) -> RobotContext:
        """The G1 with ``obstacles`` and the position limits [rad] of ``joint_limits``
        (a testbed's overrides, `Testbed.joint_limits`) in place of the URDF's."""
        from cwbp_gym.robot.pinocchio_model import (
            build_collision_model,
            build_pinocchio_model,
            set_joint_limits,
        )

        model = build_pinocchio_model()
        set_joint_limits(model, joint_limits or {})
        state = crocoddyl.StateMultibody(model)
        geometry = build_collision_model(model, REFINED_SET)
        ctx = cls(model, state, crocoddyl.ActuationModelFloatingBase(state), geometry)
        ctx.self_pairs = list(range(len(geometry.collisionPairs)))
        robot_ids = list(range(len(geometry.geometryObjects)))
        for obs in obstacles:
            oid = geometry.addGeometryObject(
                pin.GeometryObject(obs.name, 0, 0, obs.placement, obs.shape)
            )
            for rid in robot_ids:
                geometry.addCollisionPair(pin.CollisionPair(rid, oid))
                prim = geometry.geometryObjects[rid].name
                ctx.env_pairs.append((len(geometry.collisionPairs) - 1, prim, obs.name))
        return ctx

    @property
    def effort(self) -> np.ndarray:
        specs = g1.joint_specs()
        return np.array([specs[j].effort for j in g1.actuated_joints()])


def contact_primitives(frame: str) -> set[str]:
    """Refined primitives on the link of planning frame ``frame`` (exempt from collisions
    with the obstacle it touches)."""
    link = g1.PLANNING_FRAMES[frame].link
    return {p.name for p in REFINED_SET.primitives if p.parent == link}


def _limits_constraint(ctx: RobotContext, rows: str = "state") -> crocoddyl.ConstraintModelResidual:
    """Joint position and velocity limits as bounds on ``diff(x_neutral, x)`` ("state"),
    or joint position limits alone on ``q[7:]`` ("joints", `limit_residual`)."""
    m, nu = ctx.model, ctx.actuation.nu
    if rows == "joints":
        residual = ResidualModelJointPositions(ctx.state, nu)
        lo, hi = m.lowerPositionLimit[7:], m.upperPositionLimit[7:]
        return crocoddyl.ConstraintModelResidual(ctx.state, residual, lo, hi)
    x_neutral = np.concatenate([pin.neutral(m), np.zeros(m.nv)])
    inf = np.full(6, np.inf)
    lb = np.concatenate([-inf, m.lowerPositionLimit[7:], -inf, -m.velocityLimit[6:]])
    ub = np.concatenate([inf, m.upperPositionLimit[7:], inf, m.velocityLimit[6:]])
    residual = crocoddyl.ResidualModelState(ctx.state, x_neutral, nu)
    return crocoddyl.ConstraintModelResidual(ctx.state, residual, lb, ub)


def _add_contacts(ctx, cfg, phase, contacts, costs, constraints) -> None:
    state, nu, m = ctx.state, ctx.actuation.nu, ctx.model
    gains = np.asarray(cfg.contact_gains)
    for c in phase.contacts:
        fid = m.getFrameId(c.frame)
        rot = np.asarray(c.rotation)
        if c.frame in g1.FOOT_FRAMES:
            model = crocoddyl.ContactModel6D(
                state, fid, pin.SE3(rot, np.asarray(c.position)), pin.LOCAL_WORLD_ALIGNED, nu, gains
            )
            cone = crocoddyl.WrenchCone(rot, c.mu, np.asarray(FOOT_HALF_SIZE))
            residual = crocoddyl.ResidualModelContactWrenchCone(state, fid, cone, nu)
        else:
            model = crocoddyl.ContactModel3D(
                state, fid, np.asarray(c.position), pin.LOCAL_WORLD_ALIGNED, nu, gains
            )
            cone = crocoddyl.FrictionCone(rot, c.mu, cfg.friction_facets, True)
            residual = crocoddyl.ResidualModelContactFrictionCone(state, fid, cone, nu)
            if c.frame in g1.PALM_FRAMES and cfg.palm_tilt_max > 0:
                constraints.addConstraint(f"{c.frame}_tilt", _palm_tilt(ctx, cfg, fid, rot))
        contacts.addContact(c.frame, model)
        if cfg.friction == "hard":
            constraints.addConstraint(
                f"{c.frame}_friction",
                crocoddyl.ConstraintModelResidual(state, residual, cone.lb, cone.ub),
            )
        else:
            barrier = crocoddyl.ActivationModelQuadraticBarrier(
                crocoddyl.ActivationBounds(cone.lb, cone.ub)
            )
            costs.addCost(
                f"{c.frame}_friction",
                crocoddyl.CostModelResidual(state, barrier, residual),
                cfg.w_friction_barrier,
            )


def _palm_tilt(ctx, cfg, fid: int, rotation: np.ndarray) -> crocoddyl.ConstraintModelResidual:
    """A held palm flush with its surface: the tilt components (x, y) of
    ``log3(R_ref^T R)`` within ±``palm_tilt_max`` [rad]; the turn about the normal is free
    (a palm pivots on a wall)."""
    residual = crocoddyl.ResidualModelFrameRotation(ctx.state, fid, rotation, ctx.actuation.nu)
    a = cfg.palm_tilt_max
    return crocoddyl.ConstraintModelResidual(
        ctx.state, residual, np.array([-a, -a, -np.inf]), np.array([a, a, np.inf])
    )


def _add_landings(ctx, cfg, problem: Stage3Problem, t: float, constraints) -> None:
    """At the first knot of a contact (the frame was free, or held elsewhere, one knot
    before), the frame within ``landing_tolerance`` of its target, per axis (hard): the
    contact model's position gain holds a contact where it lands, not where it should."""
    if t < 0.5 * cfg.dt or cfg.landing_tolerance <= 0:
        return
    before = {
        c.frame: np.asarray(c.position)
        for c in problem.phases[problem.phase_at(t - cfg.dt)].contacts
    }
    bound = np.full(3, cfg.landing_tolerance)
    for c in problem.phases[problem.phase_at(t)].contacts:
        if c.frame in before and np.allclose(before[c.frame], c.position):
            continue
        residual = crocoddyl.ResidualModelFrameTranslation(
            ctx.state, ctx.model.getFrameId(c.frame), np.asarray(c.position), ctx.actuation.nu
        )
        constraints.addConstraint(
            f"{c.frame}_landing",
            crocoddyl.ConstraintModelResidual(ctx.state, residual, -bound, bound),
        )


def _next_contact_rotation(problem: Stage3Problem, frame: str, phase: int) -> np.ndarray | None:
    for p in problem.phases[phase:]:
        for c in p.contacts:
            if c.frame == frame:
                return np.asarray(c.rotation)
    return None


def _normal_alignment(
    state, fid: int, rotation: np.ndarray, nu: int
) -> crocoddyl.CostModelResidual:
    """A frame's z axis along ``rotation``'s (a surface normal), free to turn about it:
    the tilt components (x, y) of ``log3(R_ref^T R)``, which vanish exactly when the
    remaining rotation is about the normal."""
    r = crocoddyl.ResidualModelFrameRotation(state, fid, rotation, nu)
    return crocoddyl.CostModelResidual(
        state, crocoddyl.ActivationModelWeightedQuad(np.array([1.0, 1.0, 0.0])), r
    )


def knot_model(
    ctx: RobotContext,
    cfg: Stage3Config,
    problem: Stage3Problem,
    t: float,
    *,
    terminal: bool = False,
    collision_pairs: Sequence[int] = (),
    collision_lower: Mapping[int, float] | None = None,
    limit_barrier: bool = False,
) -> crocoddyl.IntegratedActionModelEuler:
    """The action model of the knot at time ``t`` [s] (``collision_pairs``: geometry pair
    ids constrained at this knot, hard: signed distance ≥ lower bound; ``collision_lower``
    overrides a pair's lower bound [m] (default: the margin);
    ``limit_barrier``: every constraint also as a quadratic-barrier cost of weight
    ``w_limit_barrier``, for solvers that ignore constraints)."""
    state, nu, m = ctx.state, ctx.actuation.nu, ctx.model
    k_phase = problem.phase_at(t)
    phase = problem.phases[k_phase]
    contacts = crocoddyl.ContactModelMultiple(state, nu)
    costs = crocoddyl.CostModelSum(state, nu)
    constraints = crocoddyl.ConstraintModelManager(state, nu)
    _add_contacts(ctx, cfg, phase, contacts, costs, constraints)
    _add_landings(ctx, cfg, problem, t, constraints)
    _add_tracking(ctx, cfg, problem, t, k_phase, costs, terminal)

    nj = m.nv - 6
    wx = np.concatenate(
        [
            np.full(3, cfg.wx_base_position),
            np.full(3, cfg.wx_base_orientation),
            np.full(nj, cfg.wx_joint),
            np.full(3, cfg.wx_base_velocity),
            np.full(3, cfg.wx_base_velocity),
            np.full(nj, cfg.wx_joint_velocity),
        ]
    )
    xreg = crocoddyl.ResidualModelState(state, problem.state_reference(t), nu)
    costs.addCost(
        "x_reg",
        crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(wx**2), xreg),
        cfg.w_xreg_terminal if terminal else cfg.w_xreg,
    )
    constraints.addConstraint("joint_limits", _limits_constraint(ctx, cfg.limit_rows))
    if not terminal:
        u = crocoddyl.ResidualModelControl(state, nu)
        costs.addCost("u_reg", crocoddyl.CostModelResidual(state, u), cfg.w_ureg)
        constraints.addConstraint(
            "torque_limits", crocoddyl.ConstraintModelResidual(state, u, -ctx.effort, ctx.effort)
        )
    if collision_pairs:
        constraints.addConstraint(
            "collisions",
            _collision_constraint(ctx, cfg, problem, t, collision_pairs, collision_lower),
        )
    if limit_barrier:
        # Every hard constraint of the knot also as a quadratic barrier, for FDDP.
        for name, item in constraints.constraints.todict().items():
            c = item.constraint
            barrier = crocoddyl.ActivationModelQuadraticBarrier(
                crocoddyl.ActivationBounds(np.asarray(c.lb), np.asarray(c.ub))
            )
            costs.addCost(
                f"{name}_barrier",
                crocoddyl.CostModelResidual(state, barrier, c.residual),
                cfg.w_limit_barrier,
            )
    dam = crocoddyl.DifferentialActionModelContactFwdDynamics(
        state, ctx.actuation, contacts, costs, constraints, 0.0, True
    )
    return crocoddyl.IntegratedActionModelEuler(dam, 0.0 if terminal else cfg.dt)


def _add_tracking(ctx, cfg, problem, t, k_phase, costs, terminal: bool) -> None:
    """Frame tracking of the guides (eq. 10's goal term) for the frames not in contact,
    the swing feet's orientation towards their next contact surface, and the palms'
    normals along their current or next contact surface's."""
    state, nu, m = ctx.state, ctx.actuation.nu, ctx.model
    in_contact = {c.frame: c for c in problem.phases[k_phase].contacts}
    w_goal = cfg.w_goal_terminal if terminal else cfg.w_goal
    refs = problem.frame_reference(t)
    for frame in g1.PALM_FRAMES:
        # A palm's normal along its surface's while it holds the contact and while it
        # approaches it (a 3D contact holds the point only).
        c = in_contact.get(frame)
        rot = np.asarray(c.rotation) if c else _next_contact_rotation(problem, frame, k_phase)
        if rot is not None:
            costs.addCost(
                f"{frame}_orientation",
                _normal_alignment(state, m.getFrameId(frame), rot, nu),
                cfg.w_palm_orientation,
            )
    for frame in problem.tracked_frames:
        if frame in in_contact:
            continue
        residual = crocoddyl.ResidualModelFrameTranslation(
            state, m.getFrameId(frame), np.asarray(refs[frame]), nu
        )
        weight = w_goal * (cfg.torso_weight if frame == "torso" else 1.0)
        costs.addCost(f"{frame}_goal", crocoddyl.CostModelResidual(state, residual), weight)
        if frame in g1.FOOT_FRAMES:
            rot = _next_contact_rotation(problem, frame, k_phase)
            if rot is not None:
                r = crocoddyl.ResidualModelFrameRotation(state, m.getFrameId(frame), rot, nu)
                costs.addCost(
                    f"{frame}_orientation",
                    crocoddyl.CostModelResidual(state, r),
                    cfg.w_foot_orientation,
                )


def _collision_constraint(ctx, cfg, problem, t, pairs, lower_override):
    """Signed distance ≥ bound [m] for each pair id: the margin, unless ``lower_override``
    gives the pair's bound."""
    lower = np.full(len(pairs), cfg.collision_margin)
    if lower_override:
        lower = np.array([lower_override.get(p, b) for p, b in zip(pairs, lower, strict=True)])
    residual = ResidualModelCollisionDistances(ctx.state, ctx.actuation.nu, ctx.geometry, pairs)
    return crocoddyl.ConstraintModelResidual(
        ctx.state, residual, lower, np.full(len(pairs), np.inf)
    )


def release_dt(cfg: Stage3Config) -> float:
    """`exempt_pairs`' ``release_dt`` under ``cfg`` [s]: its knot spacing with
    ``release_exempt``, else 0."""
    return cfg.dt if cfg.release_exempt else 0.0


def exempt_pairs(
    ctx: RobotContext, phases: Sequence[Stage3Phase], t: float, release_dt: float = 0.0
) -> set[int]:
    """Environment pair ids exempt from collision constraints at the knot at time ``t``
    [s]. A contact frame's primitives are exempt against the obstacle carrying its
    surface at the knots that hold the contact (the hand box and the sole box are flush
    with the surface there; their orientation is held to it by the contact model or a
    cost) and, with ``release_dt`` [s] > 0 (the knot spacing), at the knot that releases
    it, the first of the next phase: the Euler step leaves a released frame where it was
    held for that knot (its velocity is zero there), so the margin cannot hold before
    the knot after. Every other pair keeps the full constraint."""
    held_in = {phase_index(phases, t), phase_index(phases, max(t - release_dt, 0.0))}
    exempt = {
        (prim, c.obstacle)
        for k in held_in
        for c in phases[k].contacts
        if c.obstacle
        for prim in contact_primitives(c.frame)
    }
    return {pid for pid, prim, obs in ctx.env_pairs if (prim, obs) in exempt}
