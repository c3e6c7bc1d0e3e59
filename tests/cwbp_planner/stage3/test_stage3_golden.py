"""Golden Stage-3 result: the flat-ground two-phase problem (palm guides dragged into the
torso, so pass 2 has collision pairs to pull out) solved with the shipped Stage-3 settings
and polished, reproduced to 1e-9 from ``tests/cwbp_planner/golden/stage3_flat_ground.npz``
(computed in a fresh process by ``golden/compute.py``, with the PyPI wheel's solver
library). It pins the solver across refactors; a deliberate change rewrites it:
``CWBP_REGEN_GOLDEN=1 pytest tests/cwbp_planner/stage3/test_stage3_golden.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cwbp_planner.native import solver_build

GOLDEN = Path(__file__).parents[1] / "golden" / "stage3_flat_ground.npz"


def test_stage3_reproduces_its_golden_result(golden):
    got = golden("stage3_flat_ground")
    assert got["iter_pass2_continuation"] > 0  # the case exercises the collision pass


def test_the_native_solver_build_reaches_the_golden_result(golden_native):
    """-march=native rounds differently (FMA, wider vectors); on this short, well-posed
    problem the plan must still be the wheel's: the same iterations and polish, and the
    trajectory within 1e-6."""
    if not solver_build().native:
        pytest.skip("the PyPI wheel of libmim-solvers is installed")
    got = golden_native("stage3_flat_ground")
    want = dict(np.load(GOLDEN))
    assert sorted(got) == sorted(want)
    for key in want:
        if key.startswith("iter_") or key == "polished":
            assert got[key] == want[key], key
        else:
            np.testing.assert_allclose(got[key], want[key], rtol=1e-6, atol=1e-6, err_msg=key)
