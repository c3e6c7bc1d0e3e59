"""Fixtures shared by the planner tests: golden results pinned in ``golden/``."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

GOLDEN_DIR = Path(__file__).parent / "golden"


def _fresh(name: str, tmp: Path) -> dict[str, np.ndarray]:
    """The arrays of golden computation ``name``, computed in a fresh process."""
    out = tmp / f"{name}.npz"
    subprocess.run(
        [sys.executable, str(GOLDEN_DIR / "compute.py"), name, str(out)],
        check=True,
        timeout=600,
    )
    return dict(np.load(out))


def _check_golden(name: str, tmp: Path, tol: float = 1e-9) -> dict[str, np.ndarray]:
    """Computation ``name`` against ``golden/<name>.npz`` to ``tol`` (relative and
    absolute); with ``CWBP_REGEN_GOLDEN=1`` the file is rewritten instead (a deliberate
    behaviour change). Returns the computed arrays."""
    got = _fresh(name, tmp)
    path = GOLDEN_DIR / f"{name}.npz"
    if os.environ.get("CWBP_REGEN_GOLDEN"):
        np.savez_compressed(path, **got)
        pytest.skip(f"wrote {path}")
    want = dict(np.load(path))
    assert sorted(got) == sorted(want)
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=tol, atol=tol, err_msg=key)
    return got


@pytest.fixture
def golden(tmp_path: Path) -> Callable[[str], dict[str, np.ndarray]]:
    return lambda name: _check_golden(name, tmp_path)
