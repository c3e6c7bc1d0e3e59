"""Where the pipeline's guides come from: Stages 1-2, or the "linear frame interpolation"
baseline of Table I."""

from __future__ import annotations

import numpy as np

from cwbp_gym.registry import Sequence, Testbed
from cwbp_planner.guides.schedule import frame_schedules
from cwbp_planner.guides.stage1 import FRAMES
from cwbp_planner.guides.types import KinematicGuide
from cwbp_planner.pipeline.config import PipelineConfig


def linear_guide(testbed: Testbed, sequence: Sequence, base_xy) -> KinematicGuide:
    """The "linear frame interpolation" baseline: each frame on a straight line from its
    position at a phase's start to its target at the phase's end (degree-1 segments)."""
    schedules = frame_schedules(testbed, sequence, base_xy, FRAMES)
    times = np.concatenate([[0.0], np.cumsum([p.duration for p in sequence.phases])])
    cps = {
        f: np.stack(
            [
                np.stack([s.start_estimate[i], s.end_estimate[i]])
                for i in range(len(sequence.phases))
            ]
        )
        for f, s in schedules.items()
    }
    return KinematicGuide(
        control_points=cps,
        segment_times=times,
        regions={},
        phase_of_segment=np.arange(len(sequence.phases)),
    )


def build_guide(testbed: Testbed, sequence: Sequence, base_xy, cfg: PipelineConfig):
    """The configuration's guide from spawn ``base_xy`` [m]; raises `PlanInfeasible`
    when Stages 1-2 find none."""
    if cfg.linear_interpolation:
        return linear_guide(testbed, sequence, base_xy)
    from cwbp_planner.guides.solve import plan_guide

    return plan_guide(testbed, sequence, base_xy, cfg.guide)
