"""Per-frame view of a contact sequence for Stages 1-2: which phases fix the frame (contact
or hold), its start, goals and contact normals, estimates for the region search, and the
boundary constraints of its Bezier chain.

The registry's positions assume the robot at the testbed's nominal start; a spawn offset
moves the start pose and the contacts still at their start position (``from_start``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pinocchio as pin

from cwbp_gym.registry import Sequence, Testbed
from cwbp_gym.robot import g1


def start_pose(testbed: Testbed, base_xy) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Standing configuration (Pinocchio q) at ``base_xy`` and its planning-frame positions."""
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


def _tangents(n: np.ndarray) -> np.ndarray:
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, ref)
    t1 /= np.linalg.norm(t1)
    return np.stack([t1, np.cross(n, t1)])


@dataclass
class FrameSchedule:
    frame: str
    start: np.ndarray  # (3,) [m]
    fixed: list[bool]  # per phase
    contact: list[np.ndarray | None]  # per phase: contact position (None: not in contact)
    normal: list[np.ndarray | None]  # per phase: contact normal
    goal: list[np.ndarray | None]  # per phase: position at its end
    start_estimate: list[np.ndarray] = field(default_factory=list)
    end_estimate: list[np.ndarray] = field(default_factory=list)
    surfaces: list[str] = field(default_factory=list)
    _first_seg: dict[int, int] = field(default_factory=dict)

    def bind(self, phase_of) -> None:
        """Record which segments belong to which phase (call before adding constraints)."""
        self._segs = {int(i): [s for s in range(len(phase_of)) if phase_of[s] == i]
                      for i in set(phase_of)}  # fmt: skip
        self._first_seg = {i: s[0] for i, s in self._segs.items()}

    def first_segment(self, phase: int) -> int:
        return self._first_seg[int(phase)]

    def boundary_constraints(self, opti: ca.Opti, P, times, phase_of, degree: int) -> None:
        segs = self._segs
        if self.contact[0] is None:  # starts at the start pose (held or moving)
            opti.subject_to(P[0][:, 0] == ca.DM(self.start))
        if not self.fixed[0]:  # at rest
            for j in (1, 2):
                opti.subject_to(P[0][:, j] == P[0][:, 0])
        if not self.fixed[-1]:  # at rest at the end
            for j in (1, 2):
                opti.subject_to(P[-1][:, degree - j] == P[-1][:, degree])
        n_phases = len(self.fixed)
        for i in range(n_phases):
            if self.fixed[i]:
                continue
            first, last = P[segs[i][0]], P[segs[i][-1]]
            if self.goal[i] is not None:
                opti.subject_to(last[:, degree] == ca.DM(self.goal[i]))
            if i > 0 and self.normal[i - 1] is not None:  # depart along the normal
                self._along(opti, first[:, 3] - first[:, 0], self.normal[i - 1])
            if i + 1 < n_phases and self.normal[i + 1] is not None:  # approach along it
                self._along(opti, last[:, degree - 3] - last[:, degree], self.normal[i + 1])

    @staticmethod
    def _along(opti: ca.Opti, d, n: np.ndarray) -> None:
        for t in _tangents(n):
            opti.subject_to(ca.dot(ca.DM(t), d) == 0)
        opti.subject_to(ca.dot(ca.DM(n), d) >= 0)

    def initial_guess(self, times, phase_of, degree: int, polylines: dict[int, list]) -> list:
        """Control points (3, degree + 1) per segment: each phase's polyline (start, region
        waypoints, end) traversed with a smooth-step time law."""
        out = []
        for s in range(len(phase_of)):
            i = phase_of[s]
            pts = np.asarray(polylines.get(i) or [self.start_estimate[i], self.end_estimate[i]])
            seg_len = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            cum = np.concatenate([[0.0], np.cumsum(seg_len)])
            t0 = times[[k for k in range(len(phase_of)) if phase_of[k] == i][0]]
            t1 = times[[k for k in range(len(phase_of)) if phase_of[k] == i][-1] + 1]
            cols = []
            for j in range(degree + 1):
                t = times[s] + (times[s + 1] - times[s]) * j / degree
                u = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
                u = 3 * u**2 - 2 * u**3
                if cum[-1] < 1e-9:
                    cols.append(pts[0])
                    continue
                d = u * cum[-1]
                k = min(int(np.searchsorted(cum, d, side="right") - 1), len(seg_len) - 1)
                w = (d - cum[k]) / max(seg_len[k], 1e-12)
                cols.append(pts[k] + w * (pts[k + 1] - pts[k]))
            out.append(np.column_stack(cols))
        return out


def frame_schedules(
    testbed: Testbed, sequence: Sequence, base_xy, frames
) -> dict[str, FrameSchedule]:
    """One `FrameSchedule` per planning frame in ``frames``."""
    _, start = start_pose(testbed, base_xy)
    shift = np.array([*(np.asarray(base_xy) - np.asarray(testbed.start.base_xy)), 0.0])
    out = {}
    for f in frames:
        fixed, contact, normal, goal, surfaces = [], [], [], [], []
        for phase in sequence.phases:
            c = phase.contact(f)
            g = phase.goal(f)
            fixed.append(c is not None or f in phase.hold)
            pos = None if c is None else np.asarray(c.position) + (shift if c.from_start else 0.0)
            contact.append(pos)
            normal.append(None if c is None else np.asarray(c.normal, float))
            goal.append(None if g is None else np.asarray(g.position, float))
            if c is not None:
                surfaces.append(c.surface)
            if g is not None and g.surface:
                surfaces.append(g.surface)
        sch = FrameSchedule(
            f, start[f], fixed, contact, normal, goal, surfaces=sorted(set(surfaces))
        )
        here = start[f]
        for i in range(len(sequence.phases)):
            if contact[i] is not None:
                here = contact[i]
            sch.start_estimate.append(here)
            end = goal[i] if goal[i] is not None else here
            if i + 1 < len(sequence.phases) and contact[i + 1] is not None and not fixed[i]:
                end = contact[i + 1]
            sch.end_estimate.append(end)
            here = end
        out[f] = sch
    return out
