"""Fixtures of the Stage-3 tests: the robot context and the flat-ground problem module."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

pytest.importorskip("pinocchio")
pytest.importorskip("crocoddyl")
pytest.importorskip("mim_solvers")

FLAT_GROUND = Path(__file__).with_name("flat_ground.py")


def load_flat_ground() -> ModuleType:
    """`flat_ground.py` as a module (the tests run in pytest's importlib mode)."""
    spec = importlib.util.spec_from_file_location("cwbp_tests_flat_ground", FLAT_GROUND)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def flat() -> ModuleType:
    return load_flat_ground()


@pytest.fixture(scope="module")
def ctx():
    from cwbp_planner.stage3 import RobotContext

    return RobotContext.build()
