"""Bezier chains of the planning frames as affine functions of the decision vector.

Each frame's control points (S, d + 1) are CasADi SX expressions of the decision vector
``z``; the equality conditions of Stage 1 are eliminated by construction, so that the NLP
has inequality constraints only and no duplicated control points:

* a frame fixed in a phase (contact or held) sits at one point: a constant in contact or
  at the start, else the end point of its previous motion;
* a motion starts at rest (``P0 = P1 = P2``) and ends at rest (``P_{d-2} = P_{d-1} = P_d``),
  at its contact target or goal where it has one (a soft goal is a cost, see Stage 1);
* departure from a contact along its surface normal: ``P3 = P0 + a n`` (``a ≥ 0``), and
  approach to a contact along its normal: ``P_{d-3} = P_d + b n`` (``b ≥ 0``);
* C2 continuity across segments of a motion: the next segment's first three control
  points follow from the previous segment's last three and the duration ratio.

``DEGREE = 7`` is the least degree that leaves a single rest-to-rest segment a free
departure and approach point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from cwbp_planner.guides.grid import SegmentGrid
from cwbp_planner.guides.schedule import FrameSchedule

DEGREE = 7


@dataclass
class Chains:
    """Unique control points per frame and which of them each segment uses."""

    degree: int
    syms: list[ca.SX] = field(default_factory=list)  # decision-vector blocks
    z0: list[float] = field(default_factory=list)
    lbz: list[float] = field(default_factory=list)
    points: dict[str, list[ca.SX]] = field(default_factory=dict)  # (3, 1) each [m]
    const: dict[str, list[np.ndarray | None]] = field(default_factory=dict)
    ids: dict[str, np.ndarray] = field(default_factory=dict)  # (S, d + 1) point ids
    moving: dict[str, np.ndarray] = field(default_factory=dict)  # (S,) bool
    soft_goals: list[tuple[str, int, np.ndarray]] = field(default_factory=list)  # frame, id, goal

    @property
    def z(self) -> ca.SX:
        return ca.vertcat(*self.syms)

    def segment(self, frame: str, s: int) -> list[ca.SX]:
        return [self.points[frame][k] for k in self.ids[frame][s]]

    def _new(self, frame: str, expr: ca.SX, const: np.ndarray | None = None) -> int:
        self.points[frame].append(expr)
        self.const[frame].append(const)
        return len(self.points[frame]) - 1

    def constant(self, frame: str, x: np.ndarray) -> int:
        x = np.asarray(x, float)
        for k, c in enumerate(self.const[frame]):  # reuse an equal constant
            if c is not None and np.array_equal(c, x):
                return k
        return self._new(frame, ca.SX(ca.DM(x)), x)

    def variable(self, frame: str, guess: np.ndarray) -> int:
        sym = ca.SX.sym(f"{frame}_{len(self.points[frame])}", 3)
        self.syms.append(sym)
        self.z0 += list(np.asarray(guess, float))
        self.lbz += [-np.inf] * 3
        return self._new(frame, sym)

    def along(self, frame: str, base: int, normal: np.ndarray, guess: np.ndarray) -> int:
        """``P = P_base + a n`` with a new scalar ``a ≥ 0`` [m]."""
        a = ca.SX.sym(f"{frame}_a{len(self.points[frame])}")
        self.syms.append(a)
        base_pt = self.const[frame][base]
        ref = base_pt if base_pt is not None else guess
        self.z0.append(max(float(normal @ (np.asarray(guess) - ref)), 0.02))
        self.lbz.append(0.0)
        return self._new(frame, self.points[frame][base] + a * ca.DM(normal))


def build_chains(
    schedules: dict[str, FrameSchedule], grid: SegmentGrid, degree: int = DEGREE
) -> Chains:
    """The chains of every frame in ``schedules`` on ``grid``."""
    if degree < 7:
        raise ValueError(f"degree must be >= 7 (got {degree})")
    ch = Chains(degree)
    for f, sch in schedules.items():
        ch.points[f], ch.const[f] = [], []
        _frame_chain(ch, f, sch, grid)
    return ch


def _frame_chain(ch: Chains, f: str, sch: FrameSchedule, grid: SegmentGrid) -> None:
    d, T, n = ch.degree, grid.times, sch.n_phases
    S = len(grid.phase_of)
    ids = np.full((S, d + 1), -1, dtype=int)
    last = ch.constant(f, sch.first_position())
    for i in range(n):
        segs = grid.segments(i)
        if sch.fixed[i]:
            if sch.contact[i] is not None:
                last = ch.constant(f, sch.contact[i])
            ids[segs] = last
            continue
        run_start = i == 0 or sch.fixed[i - 1]
        run_end = i == n - 1 or sch.fixed[i + 1]
        for q, s in enumerate(segs):
            g = [grid.guess(f, T[s] + (T[s + 1] - T[s]) * j / d) for j in range(d + 1)]
            P: list[int | None] = [None] * (d + 1)
            if run_start and q == 0:
                P[0] = P[1] = P[2] = last
                if i > 0 and sch.normal[i - 1] is not None:
                    P[3] = ch.along(f, last, sch.normal[i - 1], g[3])
            else:
                pts, prev = ch.points[f], ids[s - 1]
                rho = (T[s + 1] - T[s]) / (T[s] - T[s - 1])
                a0, a1, a2 = pts[prev[d]], pts[prev[d - 1]], pts[prev[d - 2]]
                b1 = a0 + rho * (a0 - a1)
                b2 = 2 * b1 - a0 + rho**2 * (a0 - 2 * a1 + a2)
                P[0], P[1], P[2] = prev[d], ch._new(f, b1), ch._new(f, b2)
            if q == len(segs) - 1:
                target = sch.target(i)
                if target is not None:
                    P[d] = ch.constant(f, target)
                elif sch.goal[i] is not None:  # soft goal: a free end point, pulled by a cost
                    P[d] = ch.variable(f, g[d])
                    ch.soft_goals.append((f, P[d], sch.goal[i]))
                if run_end:
                    if P[d] is None:
                        P[d] = ch.variable(f, g[d])
                    P[d - 1] = P[d - 2] = P[d]
                    if i + 1 < n and sch.normal[i + 1] is not None:
                        P[d - 3] = ch.along(f, P[d], sch.normal[i + 1], g[d - 3])
            for j in range(d + 1):
                if P[j] is None:
                    P[j] = ch.variable(f, g[j])
            ids[s] = P
            last = int(P[d])  # type: ignore[arg-type]
    ch.ids[f] = ids
    ch.moving[f] = np.array([not sch.fixed[int(i)] for i in grid.phase_of])
