"""Golden Stage 1-2 guide: ``hole_step_on`` from its nominal start, reproduced to 1e-9
from ``tests/cwbp_planner/golden/guide_hole_step_on.npz``.

It pins the guide stages across refactors. A deliberate change of Stages 1-2 rewrites the
file: ``CWBP_REGEN_GOLDEN=1 pytest tests/cwbp_planner/guides/test_guides_golden.py``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).parents[1] / "golden" / "guide_hole_step_on.npz"


def test_guide_reproduces_its_golden_result(plan):
    _, _, _, guide = plan("hole_step_on")
    got = {f"cp_{f}": cp for f, cp in guide.control_points.items()}
    got |= {
        "segment_times": guide.segment_times,
        "phase_of_segment": guide.phase_of_segment,
        "stage2_iterations": np.array(guide.stats["stage2"].iterations),
    }
    if os.environ.get("CWBP_REGEN_GOLDEN"):
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(GOLDEN, **got)
        pytest.skip(f"wrote {GOLDEN}")
    want = dict(np.load(GOLDEN))
    assert sorted(got) == sorted(want)
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=1e-9, atol=1e-9, err_msg=key)
