"""The G1 as a Pinocchio model (free-flyer root), with the paper's locked joints.

Needs the ``planner`` extra (``pin``). The model carries the motor armatures (so its
mass matrix equals MuJoCo's ``qM``), the planning frames as ``OP_FRAME`` frames, and
`build_collision_model` turns a `CollisionSet` into a ``pinocchio.GeometryModel`` of
coal primitives with its self-collision pairs (Stage 3 / colmpc use it).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cwbp_gym.errors import MissingDependencyError, RobotModelError
from cwbp_gym.robot import g1
from cwbp_gym.robot.collision_model import REFINED_SET, Box, Capsule, CollisionSet, Sphere


def _pin() -> Any:
    try:
        import pinocchio
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise MissingDependencyError(
            "Pinocchio is needed for this call: pip install 'cwbp[planner]'"
        ) from exc
    return pinocchio


def build_pinocchio_model(locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS) -> Any:
    """``pinocchio.Model`` of the G1: free flyer + 29 joints, ``locked`` fixed at 0 rad.

    Configuration ``q = [p (3), quat (x, y, z, w), joints (nu)]``; velocity ``v =
    [v_lin (3, base frame), omega (3, base frame), joint rates (nu)]``.
    """
    pin = _pin()
    g1.actuated_joints(locked)  # validates the names
    full = pin.buildModelFromXML(g1.urdf_text(), pin.JointModelFreeFlyer())
    ids = [full.getJointId(n) for n in locked]
    model = pin.buildReducedModel(full, ids, pin.neutral(full)) if ids else full
    model.name = "g1"
    specs = g1.joint_specs()
    for name in g1.actuated_joints(locked):
        jid = model.getJointId(name)
        model.armature[model.joints[jid].idx_v] = specs[name].armature
    for frame in g1.PLANNING_FRAMES.values():
        if not model.existFrame(frame.link):
            raise RobotModelError(f"planning frame {frame.name!r}: no link {frame.link!r}")
        parent = model.frames[model.getFrameId(frame.link)]
        local = pin.SE3(np.asarray(frame.rotation, float), np.asarray(frame.offset))
        placement = parent.placement * local
        model.addFrame(
            pin.Frame(
                frame.name,
                parent.parentJoint,
                model.getFrameId(frame.link),
                placement,
                pin.FrameType.OP_FRAME,
            )
        )
    return model


def set_joint_limits(model: Any, limits: Mapping[str, tuple[float, float]]) -> None:
    """Replace the position limits [rad] of the named joints of ``model`` in place (a
    testbed's overrides of the URDF's, e.g. the tilted stairs' ankle roll widened to
    ±36°); joints ``model`` does not have (locked ones) are skipped, as in the MuJoCo
    scene, so both engines plan and simulate with the same limits."""
    for name, (lo, hi) in limits.items():
        if not model.existJointName(name):
            continue
        iq = model.joints[model.getJointId(name)].idx_q
        model.lowerPositionLimit[iq] = lo
        model.upperPositionLimit[iq] = hi


def _segment_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation whose z axis points from ``a`` to ``b`` (coal capsules lie along z)."""
    z = (b - a) / np.linalg.norm(b - a)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def build_collision_model(model: Any, collision_set: CollisionSet = REFINED_SET) -> Any:
    """``pinocchio.GeometryModel`` of ``collision_set`` on ``model`` with its self pairs.

    Geometry object names equal the primitive names.
    """
    pin = _pin()
    import coal

    geom_model = pin.GeometryModel()
    for p in collision_set.primitives:
        frame_id = model.getFrameId(p.parent)  # a link or a planning frame
        frame = model.frames[frame_id]
        if isinstance(p, Sphere):
            shape, local = coal.Sphere(p.radius), pin.SE3(np.eye(3), np.asarray(p.centre))
        elif isinstance(p, Capsule):
            a, b = np.asarray(p.a), np.asarray(p.b)
            shape = coal.Capsule(p.radius, p.length)
            local = pin.SE3(_segment_rotation(a, b), (a + b) / 2.0)
        elif isinstance(p, Box):
            shape = coal.Box(*(2.0 * np.asarray(p.half)))
            local = pin.SE3(np.asarray(p.rotation, float), np.asarray(p.centre))
        obj = pin.GeometryObject(
            p.name, frame.parentJoint, frame_id, frame.placement * local, shape
        )
        geom_model.addGeometryObject(obj)
    for a, b in collision_set.self_pairs:
        geom_model.addCollisionPair(
            pin.CollisionPair(geom_model.getGeometryId(a), geom_model.getGeometryId(b))
        )
    return geom_model
