"""cwbp_gym: the G1 robot model, confined-space testbeds, the reference-plan dataset format
and the `G1ConfinedTrack-*` Gymnasium environments.

Importing the package registers the environments and does no other work.
"""

from __future__ import annotations

import os as _os

# Offscreen rendering: EGL works on machines with Mesa and on GPUs; users may override.
_os.environ.setdefault("MUJOCO_GL", "egl")

from cwbp_gym.errors import (
    CwbpError,
    DatasetError,
    IncompatibleDatasets,
    MissingDependencyError,
    PlanInfeasible,
    RegistryError,
    RobotModelError,
)

__version__ = "0.1.0"

__all__ = [
    "CwbpError",
    "DatasetError",
    "IncompatibleDatasets",
    "MissingDependencyError",
    "PlanInfeasible",
    "RegistryError",
    "RobotModelError",
    "__version__",
]
from cwbp_gym.envs import registration as _registration  # noqa: F401  (registers the envs)
