"""A registry testbed and contact sequence as Stage-3 inputs: obstacles as coal convex
shapes, contact phases with world targets, and the IK reference's collision pairs."""

from __future__ import annotations

from collections.abc import Callable

import coal
import numpy as np
import pinocchio as pin

from cwbp_gym.registry import FLOOR, Sequence, Testbed
from cwbp_planner.stage3.collision_pass import collision_candidates
from cwbp_planner.stage3.config import Stage3Config
from cwbp_planner.stage3.problem import (
    EnvironmentObstacle,
    RobotContext,
    Stage3Phase,
    SurfaceContact,
    exempt_pairs,
    release_dt,
)
from cwbp_planner.stage3.reference import IKCollisions


def environment_obstacles(testbed: Testbed) -> tuple[EnvironmentObstacle, ...]:
    """The testbed's obstacles as coal convex shapes (the floor is a contact surface only)."""
    out = []
    for obs in testbed.obstacles:
        verts = coal.StdVec_Vec3s()
        for v in np.asarray(obs.vertices, float):
            verts.append(v)
        shape = coal.Convex.convexHull(verts, False, "")
        out.append(EnvironmentObstacle(name=obs.name, shape=shape, placement=pin.SE3.Identity()))
    return tuple(out)


def stage3_phases(
    testbed: Testbed, sequence: Sequence, shift: np.ndarray
) -> tuple[Stage3Phase, ...]:
    """Contact phases with world targets; start contacts move with the spawn ``shift`` [m]."""
    phases = []
    for phase in sequence.phases:
        contacts = []
        for c in phase.contacts:
            obstacle = testbed.surfaces[c.surface].obstacle
            contacts.append(
                SurfaceContact(
                    frame=c.frame,
                    position=np.asarray(c.position) + (shift if c.from_start else 0.0),
                    rotation=np.asarray(c.rotation),
                    mu=float(c.friction),
                    surface=c.surface,
                    obstacle="" if obstacle == FLOOR else obstacle,
                )
            )
        phases.append(Stage3Phase(duration=phase.duration, contacts=tuple(contacts)))
    return tuple(phases)


def ik_collisions(ctx: RobotContext, cfg: Stage3Config, phases) -> Callable[[float], IKCollisions]:
    """The collision pairs of the IK reference at time ``t`` [s]: Stage 3's self and
    environment pairs but those exempt at ``t``, bound by the margin."""
    candidates = collision_candidates(ctx, cfg)

    def at(t: float) -> IKCollisions:
        skip = exempt_pairs(ctx, phases, t, release_dt(cfg))
        ids = tuple(p for p in candidates if p not in skip)
        lower = np.full(len(ids), cfg.collision_margin)
        return IKCollisions(geometry=ctx.geometry, pair_ids=ids, lower=lower)

    return at
