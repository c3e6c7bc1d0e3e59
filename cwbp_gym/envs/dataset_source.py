"""Where the environments' plans come from: the default dataset, cached loading, checks.

`DEFAULT_DATASET` is the one name every registered environment resolves when no
``dataset=`` is given (an entry of ``registry/datasets.toml``).
"""

from __future__ import annotations

import os
from functools import lru_cache

from cwbp_gym.dataset import Dataset, ResolvedDataset, load_dataset, resolve_dataset
from cwbp_gym.envs.registration import DEFAULT_DATASET
from cwbp_gym.errors import DatasetError
from cwbp_gym.robot import g1

__all__ = ["DEFAULT_DATASET", "env_dataset"]

_HOW_TO = (
    f"Build one with `cwbp-planner build-dataset --out datasets/{DEFAULT_DATASET}.h5` (needs "
    "the `planner` extra) and pass it: "
    f"gymnasium.make(env_id, dataset='datasets/{DEFAULT_DATASET}.h5'); "
    "for development, `python -m cwbp_gym.envs.devdata --out dev.h5` writes a small dataset "
    "of standing plans."
)


@lru_cache(maxsize=8)
def _load(resolved: ResolvedDataset, stamp: tuple[int, int], testbed: str) -> Dataset:
    del stamp  # part of the cache key only: a rewritten file is read (and verified) again
    return load_dataset(resolved, testbed=testbed, feasible=True)


def env_dataset(
    source: str | os.PathLike[str] | Dataset | None,
    testbed: str,
    sequence: str | None = None,
    locked: tuple[str, ...] = g1.DEFAULT_LOCKED_JOINTS,
) -> Dataset:
    """The feasible plans of ``testbed`` (and ``sequence``) from ``source``: a `Dataset`, a
    path, a registry name, or None for `DEFAULT_DATASET`. Files are read once per process,
    and their sha256 checked whenever a digest is known (registry entry or sidecar; see
    `cwbp_gym.dataset.load_dataset`). To skip that check for a very large file, pass a
    `Dataset` loaded with ``verify=False``.

    Raises `DatasetError` when the source is absent, broken or fails its checksum, has no
    plan for the testbed, or was planned for another robot model.
    """
    if isinstance(source, Dataset):
        ds = source.select(testbed=testbed, feasible=True)
    else:
        name = DEFAULT_DATASET if source is None else os.fspath(source)
        try:
            resolved = resolve_dataset(name)
        except DatasetError as exc:
            if source is None or name == DEFAULT_DATASET:
                raise DatasetError(
                    f"the default dataset {DEFAULT_DATASET!r} is not available ({exc}). {_HOW_TO}"
                ) from None
            raise
        if not resolved.path.is_file():
            raise DatasetError(f"{resolved.path}: no such dataset file. {_HOW_TO}")
        st = resolved.path.stat()
        ds = _load(resolved, (st.st_mtime_ns, st.st_size), testbed)
    if sequence is not None:
        ds = ds.select(sequence=sequence)
    if len(ds) == 0:
        raise DatasetError(
            f"{ds.source}: no feasible plan for testbed {testbed!r}"
            + (f", sequence {sequence!r}" if sequence else "")
            + f"; its sequences: {ds.sequences() or 'none'}"
        )
    want = g1.actuated_joints(locked)
    if tuple(ds.meta.layout.joint_names) != want:
        raise DatasetError(
            f"{ds.source}: plans are laid out for joints "
            f"{ds.meta.layout.joint_names}, the env's robot has {want}"
        )
    if ds.meta.robot_model_hash != g1.model_hash(locked):
        raise DatasetError(
            f"{ds.source}: planned for robot model {ds.meta.robot_model_hash[:12]}, "
            f"this cwbp_gym has {g1.model_hash(locked)[:12]}; rebuild the dataset"
        )
    return ds
