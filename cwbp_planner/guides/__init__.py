"""Stages 1-2 of the paper (§IV-A, §IV-B): kinematic frame guides.

* Stage 1 (`stage1`): smooth, reachable, environment-collision-free Bézier paths of the
  planning frames through padded convex free regions (`regions`: the testbed file's, or
  IRIS regions grown from the obstacles by `iris` along `roadmap` paths; `grid`, `chains`,
  `schedule`, `reachability`), solved with IPOPT behind row screening (`nlp`);
* Stage 2 (`stage2`): the same paths refined against the robot's self-collision volumes
  (DCOL proxies, α ≥ 1) by sequential convex approximation;
* `solve.plan_guide` runs both and returns a `KinematicGuide` (`types`); `plot` draws it.

Names are imported on first use: ``import cwbp_planner.guides.types`` stays light (no
CasADi) for the pipeline and the plan readers.
"""

from __future__ import annotations

from cwbp_gym.lazy import lazy_exports

_EXPORTS = {
    "GuideConfig": "cwbp_planner.guides.stage1",
    "FRAMES": "cwbp_planner.guides.stage1",
    "GuideReport": "cwbp_planner.guides.solve",
    "KinematicGuide": "cwbp_planner.guides.types",
    "SolveStats": "cwbp_planner.guides.types",
    "check_guide": "cwbp_planner.guides.solve",
    "plan_guide": "cwbp_planner.guides.solve",
    "plot_guide": "cwbp_planner.guides.plot",
}

__all__ = sorted(_EXPORTS)
__getattr__ = lazy_exports(__name__, _EXPORTS)
