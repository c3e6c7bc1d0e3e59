"""The computations behind the golden results, each run in a fresh process.

``python tests/cwbp_planner/golden/compute.py NAME OUT.npz`` writes the arrays of ``NAME``
(``guide_hole_step_on`` or ``stage3_flat_ground``). A fresh process makes them independent
of what ran before in a test session: after a Stage-3 solve in the same process, the
Stage 1-2 guide came out 3e-9 m different (IPOPT's path is that sensitive)."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent


def guide_hole_step_on() -> dict[str, np.ndarray]:
    """``hole_step_on`` from its nominal start, the default guide settings."""
    from cwbp_gym.registry import load_sequence, load_testbed
    from cwbp_planner.guides import GuideConfig, plan_guide

    seq = load_sequence("hole_step_on")
    tb = load_testbed(seq.testbed)
    guide = plan_guide(tb, seq, tuple(tb.start.base_xy), GuideConfig())
    out = {f"cp_{f}": cp for f, cp in guide.control_points.items()}
    return out | {
        "segment_times": guide.segment_times,
        "phase_of_segment": guide.phase_of_segment,
        "stage2_iterations": np.array(guide.stats["stage2"].iterations),
    }


def stage3_flat_ground() -> dict[str, np.ndarray]:
    """The flat-ground two-phase problem with the palm guides dragged into the torso (so
    pass 2 has pairs to pull out), the shipped Stage-3 settings with short iteration
    budgets, polished as the pipeline polishes."""
    from cwbp_planner.stage3 import RobotContext, Stage3Config, solve_stage3
    from cwbp_planner.stage3.polish import check_result, polish_plan, wants_polish

    spec = importlib.util.spec_from_file_location(
        "flat_ground", HERE.parent / "stage3" / "flat_ground.py"
    )
    flat = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(flat)
    cfg = dataclasses.replace(
        Stage3Config(), max_iter_pass1=20, max_iter_pass2=10, collision_round_iters=4,
        polish_iters=10,
    )  # fmt: skip
    ctx = RobotContext.build()
    problem = flat.problem(ctx, palm_shift=0.11)
    result = solve_stage3(problem, cfg, ctx)
    report = check_result(ctx, problem, result, cfg)
    polished = wants_polish(report, cfg)
    if polished:
        result, report = polish_plan(ctx, problem, cfg, result, report)
    out = {"t": result.t, "xs": result.xs, "us": result.us, "polished": np.array(polished)}
    out |= {f"force_{k}": v for k, v in result.forces.items()}
    out |= {f"iter_{k}": np.array(s.iterations) for k, s in result.passes.items()}
    return out | {
        "defect": np.array(report.dynamics_defect),
        "penetration": np.array(report.max_penetration),
    }


if __name__ == "__main__":
    name, target = sys.argv[1], sys.argv[2]
    np.savez(target, **{"guide_hole_step_on": guide_hole_step_on,
                        "stage3_flat_ground": stage3_flat_ground}[name]())  # fmt: skip
