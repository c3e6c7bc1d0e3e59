"""The reference-plan dataset: the HDF5 format (schema version 1), its only reader and
writer, merging, and the registry of published datasets.

The format is documented field by field in ``docs/dataset.md``. Typical use::

    from cwbp_gym.dataset import load_dataset
    ds = load_dataset("cwbp-g1-v4")          # or a path; feasible plans by default
    plan = ds.closest_plan([-0.9, 0.1], testbed="Hole")
    plan.q, plan.tau, plan.contact_forces["left_foot"]

Every reader takes a registry name or a path, resolved once by `resolve_dataset` into the
file and its expected sha256 (registry entry, else ``FILE.sha256`` sidecar), which is
verified on load whenever known; ``verify=False`` opts out (`cwbp_gym.dataset.reader`).

Writing (the planner's build driver does this)::

    with DatasetWriter("out.h5", meta) as w:
        w.add(plan)
"""

from __future__ import annotations

from cwbp_gym.dataset.checksum import sha256_file, sidecar_path, verify_checksum
from cwbp_gym.dataset.collection import Dataset, load_dataset
from cwbp_gym.dataset.merge import MergeReport, check_compatible, merge_datasets
from cwbp_gym.dataset.meta import NAME_PATTERN as DATASET_NAME_PATTERN
from cwbp_gym.dataset.meta import SCHEMA_VERSION, DatasetMeta, RobotLayout, git_revision
from cwbp_gym.dataset.plan import PLAN_KINDS, Feasibility, FrameReference, Plan, plans_equal
from cwbp_gym.dataset.reader import (
    Migration,
    iter_plans,
    read_failures,
    read_index,
    read_meta,
    read_plans,
    register_migration,
)
from cwbp_gym.dataset.registry import ResolvedDataset, resolve_dataset
from cwbp_gym.dataset.writer import DatasetWriter, write_dataset

__all__ = [
    "DATASET_NAME_PATTERN",
    "PLAN_KINDS",
    "SCHEMA_VERSION",
    "Dataset",
    "DatasetMeta",
    "DatasetWriter",
    "Feasibility",
    "FrameReference",
    "MergeReport",
    "Migration",
    "Plan",
    "ResolvedDataset",
    "RobotLayout",
    "check_compatible",
    "git_revision",
    "iter_plans",
    "load_dataset",
    "merge_datasets",
    "plans_equal",
    "read_failures",
    "read_index",
    "read_meta",
    "read_plans",
    "register_migration",
    "resolve_dataset",
    "sha256_file",
    "sidecar_path",
    "verify_checksum",
    "write_dataset",
]
