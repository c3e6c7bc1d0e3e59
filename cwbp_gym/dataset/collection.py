"""`Dataset`: plans loaded into memory (NumPy only, picklable), with selection and the
env's spawn rule `closest_plan`."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from cwbp_gym.dataset.format import INDEX_DTYPE, index_row
from cwbp_gym.dataset.meta import DatasetMeta
from cwbp_gym.dataset.plan import Plan
from cwbp_gym.dataset.reader import read_plans
from cwbp_gym.dataset.registry import ResolvedDataset, resolve_dataset
from cwbp_gym.errors import DatasetError

__all__ = ["Dataset", "load_dataset"]


@dataclass(frozen=True, eq=False)
class Dataset:
    """An immutable, in-memory set of plans from one file. Holds no file handle."""

    meta: DatasetMeta
    plans: tuple[Plan, ...]
    source: str  # the file the plans came from
    sha256: str | None = None  # digest the file was verified against on load (None: not)

    def __len__(self) -> int:
        return len(self.plans)

    def __iter__(self) -> Iterator[Plan]:
        return iter(self.plans)

    def __getitem__(self, key: int | str) -> Plan:
        """A plan by position or by job id."""
        if isinstance(key, str):
            for plan in self.plans:
                if plan.job_id == key:
                    return plan
            raise DatasetError(f"{self.source}: no plan with job id {key!r}")
        return self.plans[key]

    @property
    def index(self) -> np.ndarray:
        """Structured array, one row per plan (fields of `format.INDEX_DTYPE`)."""
        return np.array([index_row(p) for p in self.plans], dtype=INDEX_DTYPE)

    @property
    def testbeds(self) -> list[str]:
        return sorted({p.testbed for p in self.plans})

    def sequences(self, testbed: str | None = None) -> list[str]:
        return sorted({p.sequence for p in self.plans if testbed in (None, p.testbed)})

    def select(
        self,
        *,
        testbed: str | None = None,
        sequence: str | None = None,
        feasible: bool | None = None,
        plan_kind: str | None = None,
        knee_style: str | None = None,
    ) -> Dataset:
        """The plans matching every given filter (None: any), as a new Dataset."""
        want = {
            "testbed": testbed,
            "sequence": sequence,
            "plan_kind": plan_kind,
            "knee_style": knee_style,
        }
        kept = tuple(
            p
            for p in self.plans
            if all(v is None or getattr(p, k) == v for k, v in want.items())
            and (feasible is None or p.feasibility.feasible == feasible)
        )
        return Dataset(meta=self.meta, plans=kept, source=self.source, sha256=self.sha256)

    def closest_plan(
        self,
        initial_base_xy: Sequence[float] | np.ndarray,
        *,
        testbed: str | None = None,
        sequence: str | None = None,
    ) -> Plan:
        """The plan whose initial base (x, y) [m] is nearest (Euclidean) to the query.

        Ties go to the plan stored first, so the choice is deterministic.
        """
        pool = self.select(testbed=testbed, sequence=sequence).plans
        if not pool:
            raise DatasetError(
                f"{self.source}: no plan for testbed={testbed!r}, "
                f"sequence={sequence!r}; it has {self.testbeds}"
            )
        xy = np.asarray(initial_base_xy, dtype=float).reshape(2)
        starts = np.stack([p.initial_base_xy for p in pool])  # (n, 2)
        return pool[int(np.argmin(np.linalg.norm(starts - xy, axis=1)))]


def load_dataset(
    source: str | os.PathLike[str] | ResolvedDataset,
    *,
    testbed: str | None = None,
    sequence: str | None = None,
    feasible: bool | None = True,
    plan_kind: str | None = None,
    verify: bool | None = None,
) -> Dataset:
    """Load plans into memory from a dataset name (``registry/datasets.toml``) or a path.

    By default only feasible plans are loaded (`feasible=None` loads all). The whole file's
    sha256 is checked whenever a digest is known: a name's published one, else the
    ``FILE.sha256`` sidecar beside a path (``verify=True`` requires one, ``verify=False``
    skips the check for very large files; see `cwbp_gym.dataset.reader`). A mismatch
    raises `DatasetError` naming the file; the returned `Dataset.sha256` is the digest
    verified, None when none was.
    """
    resolved = resolve_dataset(source)
    meta, plans = read_plans(
        resolved,
        testbed=testbed,
        sequence=sequence,
        feasible=feasible,
        plan_kind=plan_kind,
        verify=verify,
    )
    verified = resolved.sha256 if verify is not False else None
    return Dataset(meta=meta, plans=tuple(plans), source=str(resolved.path), sha256=verified)
