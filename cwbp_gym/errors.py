"""The package's exception hierarchy: every error a user can provoke is a `CwbpError`."""

from __future__ import annotations

__all__ = [
    "CwbpError",
    "DatasetError",
    "IncompatibleDatasets",
    "MissingDependencyError",
    "PlanInfeasible",
    "RegistryError",
    "RobotModelError",
]


class CwbpError(Exception):
    """Base class of every error raised on purpose by `cwbp_gym` and `cwbp_planner`."""


class RegistryError(CwbpError):
    """A testbed, sequence or dataset registry file is malformed (names the file, entry, fault)."""


class DatasetError(CwbpError):
    """A dataset file is missing, truncated, corrupt, of the wrong schema or fails its checksum."""


class IncompatibleDatasets(DatasetError):
    """Dataset files (or a file and a new build) cannot share one file: different robot
    models or layouts, or one testbed/sequence name defined two ways (names both sources)."""


class RobotModelError(CwbpError):
    """The robot description cannot be found or built as asked (e.g. unknown joint to lock)."""


class PlanInfeasible(CwbpError):
    """A planning stage failed to produce a feasible result; `reason` says why."""

    def __init__(self, reason: str, *, stage: str | None = None) -> None:
        self.reason = reason
        self.stage = stage
        super().__init__(f"[{stage}] {reason}" if stage else reason)


class MissingDependencyError(CwbpError, ImportError):
    """An optional extra (e.g. `cwbp[planner]`) is needed for this call but not installed."""
