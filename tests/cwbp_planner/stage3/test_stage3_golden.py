"""Golden Stage-3 result: the flat-ground two-phase problem (palm guides dragged into the
torso, so pass 2 has collision pairs to pull out) solved with the shipped Stage-3 settings
and polished, reproduced to 1e-9 from ``tests/cwbp_planner/golden/stage3_flat_ground.npz``.

It pins the solver's behaviour across refactors. A deliberate change of Stage 3 rewrites
the file: ``CWBP_REGEN_GOLDEN=1 pytest tests/cwbp_planner/stage3/test_stage3_golden.py``.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from cwbp_planner.stage3 import Stage3Config, solve_stage3
from cwbp_planner.stage3.polish import check_result, polish_plan, wants_polish

GOLDEN = Path(__file__).parents[1] / "golden" / "stage3_flat_ground.npz"
#: Short iteration budgets keep the test at seconds; the shipped settings otherwise.
SETTINGS = dataclasses.replace(
    Stage3Config(), max_iter_pass1=20, max_iter_pass2=10, collision_round_iters=4,
    polish_iters=10,
)  # fmt: skip


def _arrays(ctx, flat) -> dict[str, np.ndarray]:
    problem = flat.problem(ctx, palm_shift=0.11)
    result = solve_stage3(problem, SETTINGS, ctx)
    report = check_result(ctx, problem, result, SETTINGS)
    polished = wants_polish(report, SETTINGS)
    if polished:
        result, report = polish_plan(ctx, problem, SETTINGS, result, report)
    out = {"t": result.t, "xs": result.xs, "us": result.us, "polished": np.array(polished)}
    out |= {f"force_{k}": v for k, v in result.forces.items()}
    out |= {f"iter_{k}": np.array(s.iterations) for k, s in result.passes.items()}
    out |= {
        "defect": np.array(report.dynamics_defect),
        "penetration": np.array(report.max_penetration),
    }
    return out


def test_stage3_reproduces_its_golden_result(ctx, flat):
    got = _arrays(ctx, flat)
    assert got["iter_pass2"] > 0  # the case exercises the collision pass
    if os.environ.get("CWBP_REGEN_GOLDEN"):
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(GOLDEN, **got)
        pytest.skip(f"wrote {GOLDEN}")
    want = dict(np.load(GOLDEN))
    assert sorted(got) == sorted(want)
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=1e-9, atol=1e-9, err_msg=key)
