"""`KinematicGuide`: the output of Stages 1-2 — per-frame piecewise Bezier paths."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cwbp_gym import bezier


@dataclass
class SolveStats:
    """One stage's IPOPT solve: status, iterations, wall time [s], objective, extras."""

    status: str
    success: bool
    iterations: int
    time: float
    objective: float
    extra: dict = field(default_factory=dict)


@dataclass
class KinematicGuide:
    """Per planning frame: control points (S, d + 1, 3) [m] over shared ``segment_times``
    (S + 1,) [s]; the free region of each segment ("" where the frame is fixed); the phase
    of each segment (S,); solver statistics per stage ("stage1", "stage2")."""

    control_points: dict[str, np.ndarray]
    segment_times: np.ndarray
    regions: dict[str, list[str]]
    phase_of_segment: np.ndarray  # (S,) int
    stats: dict[str, SolveStats] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.segment_times[-1] - self.segment_times[0])

    @property
    def degree(self) -> int:
        return int(next(iter(self.control_points.values())).shape[1] - 1)

    def evaluate(self, frame: str, t: np.ndarray | float, order: int = 0) -> np.ndarray:
        """``order``-th time derivative of ``frame``'s path at times ``t`` [s]: (len(t), 3)
        [m/sᵒʳᵈᵉʳ]; times outside the guide are clamped to its ends."""
        return bezier.evaluate(self.control_points[frame], self.segment_times, t, order)

    def positions(self, t: float) -> dict[str, np.ndarray]:
        """All frames' positions (3,) [m] at time ``t`` [s]."""
        return {f: self.evaluate(f, t)[0] for f in self.control_points}

    def to_npz(self, path: str | Path) -> None:
        """Write the guide (arrays, regions and stats) to an ``.npz`` file."""
        meta = {"regions": self.regions, "stats": {k: asdict(s) for k, s in self.stats.items()}}
        np.savez(
            path,
            segment_times=self.segment_times,
            phase_of_segment=self.phase_of_segment,
            meta=np.array(json.dumps(meta, default=float)),
            **{f"cp_{f}": cp for f, cp in self.control_points.items()},
        )

    @classmethod
    def from_npz(cls, path: str | Path) -> KinematicGuide:
        """Read a guide written by `to_npz`."""
        with np.load(path) as z:
            meta = json.loads(str(z["meta"])) if "meta" in z else {"regions": {}, "stats": {}}
            cps = {k[3:]: z[k] for k in z.files if k.startswith("cp_")}
            return cls(
                control_points=cps,
                segment_times=z["segment_times"],
                regions=meta["regions"],
                phase_of_segment=z["phase_of_segment"],
                stats={k: SolveStats(**v) for k, v in meta["stats"].items()},
            )
