"""File-level metadata of a reference-plan dataset: robot layout, provenance, schema version.

Metadata is fixed when a file is created (Minari's rule): a writer takes a `DatasetMeta`
and stamps the creation time; nothing edits it afterwards.
"""

from __future__ import annotations

import json
import re
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from cwbp_gym.errors import DatasetError

__all__ = [
    "NAME_PATTERN",
    "SCHEMA_VERSION",
    "DatasetMeta",
    "RobotLayout",
    "git_revision",
    "utc_now",
]

#: Version of the on-disk layout documented in ``docs/dataset.md``.
SCHEMA_VERSION = 1
#: Dataset ids are ``name-vN`` (lower case, digits, ``-`` and ``_``; N >= 1).
NAME_PATTERN = re.compile(r"^[a-z0-9][a-z0-9_-]*-v[1-9][0-9]*$")
#: Wrench dimension of a contact: 6 = force + torque (feet), 3 = point force (palms).
CONTACT_DIMS = (3, 6)


@dataclass(frozen=True, kw_only=True)
class RobotLayout:
    """Dimensions and names the arrays of every plan in a file are laid out by.

    For the G1 in its default locked model: nq = 7 + 27 = 34, nv = 33, nu = 27,
    end effectors (left_foot, right_foot, left_palm, right_palm) with contact dims
    (6, 6, 3, 3), planning frames (torso, left_palm, right_palm, left_knee, right_knee,
    left_foot, right_foot). q[:7] is the free-flyer base: position [m] then a unit
    quaternion in Pinocchio's order (x, y, z, w).
    """

    nq: int
    nv: int
    nu: int
    joint_names: tuple[str, ...]  # (nu,) actuated joints, the order of q[7:], v[6:], tau
    end_effectors: tuple[str, ...]  # (n_ee,) column order of contact arrays
    contact_dims: tuple[int, ...]  # (n_ee,) 6 or 3 per end effector
    planning_frames: tuple[str, ...]  # frames that carry Bezier references
    quaternion_order: str = "xyzw"  # Pinocchio's convention; the only one accepted
    joint_position_limits: tuple[tuple[float, float], ...] | None = None  # (nu, 2) [rad]
    torque_limits: tuple[float, ...] | None = None  # (nu,) [N m], symmetric |tau| bound

    def __post_init__(self) -> None:
        faults = []
        if self.nq != self.nv + 1 or self.nv != self.nu + 6:
            faults.append(f"nq={self.nq}, nv={self.nv}, nu={self.nu} is not a free-flyer model")
        if len(self.joint_names) != self.nu:
            faults.append(f"{len(self.joint_names)} joint names for nu={self.nu}")
        if len(self.contact_dims) != len(self.end_effectors):
            faults.append("contact_dims and end_effectors differ in length")
        if any(d not in CONTACT_DIMS for d in self.contact_dims):
            faults.append(f"contact_dims {self.contact_dims} not all in {CONTACT_DIMS}")
        if self.quaternion_order != "xyzw":
            faults.append(f"quaternion_order {self.quaternion_order!r} (only 'xyzw' is used)")
        if self.joint_position_limits is not None and len(self.joint_position_limits) != self.nu:
            faults.append("joint_position_limits must have nu rows")
        if self.torque_limits is not None and len(self.torque_limits) != self.nu:
            faults.append("torque_limits must have nu entries")
        for names in (self.joint_names, self.end_effectors, self.planning_frames):
            if len(set(names)) != len(names) or any("/" in n or not n for n in names):
                faults.append(f"names must be unique, non-empty and free of '/': {names}")
        if faults:
            raise DatasetError("invalid robot layout: " + "; ".join(faults))

    @property
    def contact_dim(self) -> dict[str, int]:
        """End effector name -> wrench dimension (6 or 3)."""
        return dict(zip(self.end_effectors, self.contact_dims, strict=True))

    def to_json(self) -> str:
        return json.dumps(
            {
                "nq": self.nq,
                "nv": self.nv,
                "nu": self.nu,
                "joint_names": list(self.joint_names),
                "end_effectors": list(self.end_effectors),
                "contact_dims": list(self.contact_dims),
                "planning_frames": list(self.planning_frames),
                "quaternion_order": self.quaternion_order,
                "joint_position_limits": self.joint_position_limits,
                "torque_limits": self.torque_limits,
            },
            sort_keys=True,
        )

    @classmethod
    def from_json(cls, text: str) -> RobotLayout:
        d = json.loads(text)
        lim = d.get("joint_position_limits")
        tl = d.get("torque_limits")
        return cls(
            nq=int(d["nq"]),
            nv=int(d["nv"]),
            nu=int(d["nu"]),
            joint_names=tuple(d["joint_names"]),
            end_effectors=tuple(d["end_effectors"]),
            contact_dims=tuple(int(x) for x in d["contact_dims"]),
            planning_frames=tuple(d["planning_frames"]),
            quaternion_order=d["quaternion_order"],
            joint_position_limits=None
            if lim is None
            else tuple((float(a), float(b)) for a, b in lim),
            torque_limits=None if tl is None else tuple(float(x) for x in tl),
        )


@dataclass(frozen=True, kw_only=True)
class DatasetMeta:
    """Provenance and layout of one dataset file (HDF5 root attributes).

    `planner_config`, `testbed_hashes`, `sequence_hashes` and `extra` must be
    JSON-serialisable; hashes are hex sha256 digests of the registry definitions.
    """

    name: str  # dataset id "name-vN"
    layout: RobotLayout
    robot_model_hash: str  # hex digest identifying the robot model the plans were made with
    planner_config: Mapping[str, Any]
    testbed_hashes: Mapping[str, str]  # testbed name -> sha256 of its definition
    sequence_hashes: Mapping[str, str]  # "testbed/sequence" -> sha256 of its definition
    package_version: str  # cwbp_gym.__version__ of the writer
    git_revision: str  # commit of the writer's checkout ("+dirty" if modified), or "unknown"
    created: str = ""  # ISO 8601 UTC; "" until a writer stamps it
    schema_version: int = SCHEMA_VERSION
    extra: Mapping[str, Any] = field(default_factory=dict)  # e.g. {"merged_from": [...]}

    def __post_init__(self) -> None:
        if not NAME_PATTERN.match(self.name):
            raise DatasetError(
                f"dataset name {self.name!r} must look like 'name-vN' (e.g. 'cwbp-g1-v1')"
            )
        try:
            for obj in (self.planner_config, self.testbed_hashes, self.sequence_hashes, self.extra):
                json.dumps(obj, sort_keys=True)
        except TypeError as exc:
            raise DatasetError(f"dataset metadata is not JSON-serialisable: {exc}") from None


def utc_now() -> str:
    """Current time, ISO 8601 in UTC with seconds."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def git_revision(where: Path | None = None) -> str:
    """The commit of the checkout holding `where` (default: this package), or "unknown"."""
    cwd = where or Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=10
        )
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=10,
        )
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
