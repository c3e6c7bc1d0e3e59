"""Per-frame view of a contact sequence for Stages 1-2: in which phases a frame is fixed
(in contact or held), its start, goals and contact normals, and where it is estimated to
be at every phase boundary (for the region search, the time split and the initial guess).

**Estimates.** A frame's position at the end of a phase is its next contact, else its
goal (a knee style's goal is *soft*: Stage 1 pulls the knee towards it by a cost, and its
estimate is moved into the knee's free space), else (a frame the sequence leaves free,
e.g. the torso while the feet climb) an *anchor* estimate that keeps the start pose's
offsets: the torso over the feet's mean, a knee over its foot, a palm beside the torso
(`ANCHORS`), moved into the frame's free space. Frames are estimated in the order
of `ANCHORS`, so each anchor is known before the frames that follow it.

The registry's positions assume the robot at the testbed's nominal start; a spawn offset
moves the start pose and the contacts still at their start position (``from_start``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from cwbp_gym.registry import Sequence, Testbed
from cwbp_gym.robot import g1

#: Which frames a free frame's estimate follows (the start pose's offset kept).
ANCHORS: dict[str, tuple[str, ...]] = {
    "left_foot": ("left_foot",),
    "right_foot": ("right_foot",),
    "torso": ("left_foot", "right_foot"),
    "left_knee": ("left_foot",),
    "right_knee": ("right_foot",),
    "left_palm": ("torso",),
    "right_palm": ("torso",),
}


def start_pose(testbed: Testbed, base_xy) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Standing configuration (Pinocchio q) at ``base_xy`` [m] and its planning-frame
    positions (3,) [m]."""
    from cwbp_gym.robot.pinocchio_model import build_pinocchio_model

    model = build_pinocchio_model()
    data = model.createData()
    q = pin.neutral(model)
    q[7:] = g1.standing_joint_positions()
    yaw = testbed.start.yaw
    q[3:7] = [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
    pin.framesForwardKinematics(model, data, q)
    sole = min(data.oMf[model.getFrameId(f)].translation[2] for f in g1.FOOT_FRAMES)
    q[:2] = base_xy
    q[2] = testbed.start.ground_z - sole
    pin.framesForwardKinematics(model, data, q)
    return q, {f: data.oMf[model.getFrameId(f)].translation.copy() for f in g1.PLANNING_FRAMES}


@dataclass
class FrameSchedule:
    """One planning frame through the phases (lists have one entry per phase)."""

    frame: str
    start: np.ndarray  # (3,) start-pose position [m]
    fixed: list[bool]  # in contact or held
    contact: list[np.ndarray | None]  # contact position [m] (None: not in contact)
    normal: list[np.ndarray | None]  # contact surface normal (unit)
    goal: list[np.ndarray | None]  # position at the phase's end [m]
    soft: list[bool]  # the goal is a knee style's (a cost in Stage 1, not a constraint)
    surfaces: list[str] = field(default_factory=list)  # contact surfaces it ever touches
    start_estimate: list[np.ndarray] = field(default_factory=list)  # (3,) [m]
    end_estimate: list[np.ndarray] = field(default_factory=list)  # (3,) [m]

    @property
    def n_phases(self) -> int:
        return len(self.fixed)

    def first_position(self) -> np.ndarray:
        """Where the frame is when the sequence starts (phase 0's contact or the start)."""
        return self.contact[0] if self.contact[0] is not None else self.start

    def target(self, i: int) -> np.ndarray | None:
        """The prescribed end of moving phase ``i``: the next contact, else its hard goal."""
        if i + 1 < self.n_phases and self.contact[i + 1] is not None:
            return self.contact[i + 1]
        return None if self.soft[i] else self.goal[i]


def _base(
    testbed: Testbed, sequence: Sequence, base_xy, frame: str, start: np.ndarray
) -> FrameSchedule:
    shift = np.array([*(np.asarray(base_xy, float) - np.asarray(testbed.start.base_xy)), 0.0])
    fixed, contact, normal, goal, soft, surfaces = [], [], [], [], [], set()
    for phase in sequence.phases:
        c, g = phase.contact(frame), phase.goal(frame)
        fixed.append(c is not None or frame in phase.hold)
        contact.append(
            None if c is None else np.asarray(c.position) + (shift if c.from_start else 0.0)
        )
        normal.append(None if c is None else np.asarray(c.normal, float))
        goal.append(None if g is None else np.asarray(g.position, float))
        soft.append(g is not None and g.from_knee_style)
        surfaces |= {c.surface} if c is not None else set()
        surfaces |= {g.surface} if g is not None and g.surface else set()
    return FrameSchedule(frame, start, fixed, contact, normal, goal, soft, sorted(surfaces))


def frame_schedules(
    testbed: Testbed,
    sequence: Sequence,
    base_xy,
    frames: Iterable[str],
    project: Callable[[str, np.ndarray], np.ndarray] | None = None,
) -> dict[str, FrameSchedule]:
    """One `FrameSchedule` per planning frame in ``frames``, with boundary estimates;
    ``project(frame, x)`` (optional) moves an anchor estimate into the frame's free space."""
    _, pose = start_pose(testbed, base_xy)
    frames = tuple(frames)
    out = {f: _base(testbed, sequence, base_xy, f, pose[f]) for f in frames}
    n = len(sequence.phases)
    bound: dict[str, list[np.ndarray]] = {}  # estimate at each phase boundary (n + 1)
    for f in [f for f in ANCHORS if f in out]:
        sch = out[f]
        here = [sch.first_position()]
        for i in range(n):
            if sch.fixed[i]:
                here.append(sch.contact[i] if sch.contact[i] is not None else here[-1])
                continue
            end = sch.target(i)
            if end is None and sch.goal[i] is not None:  # a soft goal, moved into free space
                end = project(f, sch.goal[i]) if project is not None else sch.goal[i]
            if end is None:
                anchors = [a for a in ANCHORS[f] if a in bound]
                if anchors:
                    ref = np.mean([bound[a][i + 1] for a in anchors], axis=0)
                    ref0 = np.mean([pose[a] for a in anchors], axis=0)
                    end = ref + (pose[f] - ref0)
                    end = project(f, end) if project is not None else end
                else:
                    end = here[-1]
            here.append(np.asarray(end, float))
        bound[f] = here
        sch.start_estimate = here[:-1]
        sch.end_estimate = here[1:]
    return out
