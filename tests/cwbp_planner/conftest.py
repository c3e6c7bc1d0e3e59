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


def wheel_env() -> dict[str, str] | None:
    """The environment of a process that runs the PyPI wheel's libmim-solvers: None on a
    wheel install; on a native one (`cwbp_planner.native`), ``LD_LIBRARY_PATH`` to the
    wheel's library that the native build kept."""
    from cwbp_planner.native import solver_build, wheel_library_dir

    build = solver_build()
    if not build.native:
        return None
    where = wheel_library_dir(build.library)
    if not (where / build.library.name).exists():
        pytest.fail(f"a native libmim-solvers install without the wheel's library in {where}")
    path = os.environ.get("LD_LIBRARY_PATH", "")
    return dict(os.environ, LD_LIBRARY_PATH=f"{where}:{path}" if path else str(where))


def _fresh(name: str, tmp: Path, native: bool = False) -> dict[str, np.ndarray]:
    """The arrays of golden computation ``name``, computed in a fresh process: with the
    PyPI wheel's solver library (the goldens are its numbers, the same on every x86-64
    CPU), or with ``native`` the installed one."""
    out = tmp / f"{name}{'_native' if native else ''}.npz"
    subprocess.run(
        [sys.executable, str(GOLDEN_DIR / "compute.py"), name, str(out)],
        check=True,
        timeout=600,
        env=None if native else wheel_env(),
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


@pytest.fixture
def golden_native(tmp_path: Path) -> Callable[[str], dict[str, np.ndarray]]:
    """Golden computation ``name`` with the installed solver library (a native build's
    rounding differs from the wheel's); the caller compares it with the golden file."""
    return lambda name: _fresh(name, tmp_path, native=True)
