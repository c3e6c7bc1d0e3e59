"""`KinematicGuide`: the output of Stages 1-2 — per-frame piecewise Bezier paths."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cwbp_gym import bezier


@dataclass
class SolveStats:
    """One IPOPT solve: status, iterations, wall time [s], objective."""

    status: str
    success: bool
    iterations: int
    time: float
    objective: float
    extra: dict = field(default_factory=dict)


@dataclass
class KinematicGuide:
    """Per planning frame: control points (S, d + 1, 3) [m] over shared ``segment_times``
    (S + 1,) [s]; the free region of each segment; solver statistics per stage."""

    control_points: dict[str, np.ndarray]
    segment_times: np.ndarray
    regions: dict[str, list[str]]
    phase_of_segment: np.ndarray  # (S,) int
    stats: dict[str, SolveStats] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.segment_times[-1] - self.segment_times[0])

    def evaluate(self, frame: str, t: np.ndarray | float, order: int = 0) -> np.ndarray:
        """``order``-th time derivative of ``frame``'s path at times ``t``: (len(t), 3)."""
        return bezier.evaluate(self.control_points[frame], self.segment_times, t, order)

    def positions(self, t: float) -> dict[str, np.ndarray]:
        """All frames' positions (3,) [m] at time ``t`` [s]."""
        return {f: self.evaluate(f, t)[0] for f in self.control_points}

    def to_npz(self, path) -> None:
        np.savez(path, segment_times=self.segment_times, phase_of_segment=self.phase_of_segment,
                 **{f"cp_{f}": cp for f, cp in self.control_points.items()})  # fmt: skip
