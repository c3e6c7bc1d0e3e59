"""Golden Stage-3 result: the flat-ground two-phase problem (palm guides dragged into the
torso, so pass 2 has collision pairs to pull out) solved with the shipped Stage-3 settings
and polished, reproduced to 1e-9 from ``tests/cwbp_planner/golden/stage3_flat_ground.npz``
(computed in a fresh process by ``golden/compute.py``). It pins the solver across
refactors; a deliberate change rewrites it:
``CWBP_REGEN_GOLDEN=1 pytest tests/cwbp_planner/stage3/test_stage3_golden.py``.
"""

from __future__ import annotations


def test_stage3_reproduces_its_golden_result(golden):
    got = golden("stage3_flat_ground")
    assert got["iter_pass2"] > 0  # the case exercises the collision pass
