"""Golden Stage 1-2 guide: ``hole_step_on`` from its nominal start, reproduced to 1e-9
from ``tests/cwbp_planner/golden/guide_hole_step_on.npz`` (computed in a fresh process by
``golden/compute.py``). It pins the guide stages across refactors; a deliberate change
rewrites it: ``CWBP_REGEN_GOLDEN=1 pytest tests/cwbp_planner/guides/test_guides_golden.py``.
"""

from __future__ import annotations


def test_guide_reproduces_its_golden_result(golden):
    got = golden("guide_hole_step_on")
    assert got["stage2_iterations"] > 0
