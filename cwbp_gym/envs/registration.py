"""All registrations of the suite, with string entry points (Gymnasium's envs/__init__.py
style). Importing this module registers the ids and does nothing else: the testbed names
come from the registry folder's listing (no file is read, no dataset opened, no model
compiled until `gymnasium.make`), and a broken or missing registry never fails the import
(a broken file is reported when its env is made).

Ids: ``G1ConfinedTrack-<Testbed>-v0`` for every testbed of the registry (``$CWBP_REGISTRY``
included), the paper's three always; ``G1ConfinedTrack-v0`` takes the testbed as an argument
(any testbed, also one added after import).

>>> import gymnasium, cwbp_gym
>>> env = gymnasium.make("G1ConfinedTrack-ObstructedHole-v0")  # the shipped dataset
>>> env = gymnasium.make("G1ConfinedTrack-Hole-v0", dataset="plans.h5", dr=False)
>>> env = gymnasium.make("G1ConfinedTrack-v0", testbed="Narrow", dataset="narrow-v1.h5")
>>> vec = gymnasium.make_vec("G1ConfinedTrack-Hole-v0", num_envs=4096,
...                          vectorization_mode="vector_entry_point", device="cuda:0")
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym

from cwbp_gym.errors import RegistryError
from cwbp_gym.registry.location import NAME_PATTERN, names

__all__ = [
    "DEFAULT_DATASET",
    "ENTRY_POINT",
    "ENV_IDS",
    "TESTBED_ARG_ID",
    "VECTOR_ENTRY_POINT",
    "env_id",
    "register_envs",
    "registry_env_ids",
]

#: The shipped default dataset every id resolves when ``dataset=`` is not given
#: (an id of ``registry/datasets.toml``; it holds plans of the paper's testbeds only).
DEFAULT_DATASET = "cwbp-g1-v12"
ENTRY_POINT = "cwbp_gym.envs.g1_confined_track:G1ConfinedTrackEnv"
#: The batched env behind ``gymnasium.make_vec(id, num_envs=N,
#: vectorization_mode="vector_entry_point", device=...)`` (`cwbp_gym.vec`).
VECTOR_ENTRY_POINT = "cwbp_gym.vec.gym_vector:G1ConfinedTrackVectorEnv"
#: The paper's suite: env id -> testbed (registered whatever the registry holds).
ENV_IDS: dict[str, str] = {
    "G1ConfinedTrack-Hole-v0": "Hole",
    "G1ConfinedTrack-ObstructedHole-v0": "ObstructedHole",
    "G1ConfinedTrack-TiltedStairs-v0": "TiltedStairs",
}
#: The id that takes the testbed as an argument: ``gymnasium.make(TESTBED_ARG_ID, testbed=...)``.
TESTBED_ARG_ID = "G1ConfinedTrack-v0"


def _id(testbed: str) -> str:
    return f"G1ConfinedTrack-{testbed}-v0"


def registry_env_ids(registry: str | Path | None = None) -> dict[str, str]:
    """Env id -> testbed for the paper's testbeds and every testbed file of the registry
    (its listing only; names that are not valid testbed names are left out: they fail to
    load). Without a registry folder: the paper's ids."""
    try:
        listed = [n for n in names("testbed", registry) if NAME_PATTERN.match(n)]
    except RegistryError:
        listed = []
    return {**ENV_IDS, **{_id(n): n for n in listed if _id(n) not in ENV_IDS}}


def env_id(testbed: str, registry: str | Path | None = None) -> str:
    """The id of a testbed's env; ValueError naming the valid testbeds."""
    ids = registry_env_ids(registry)
    if _id(testbed) in ids:
        return _id(testbed)
    raise ValueError(f"no env for testbed {testbed!r}; valid: {sorted(ids.values())}")


def _register(i: str, kwargs: dict[str, str]) -> None:
    if i in gym.registry:
        if gym.registry[i].entry_point != ENTRY_POINT:
            raise gym.error.Error(f"{i} is already registered by {gym.registry[i].entry_point}")
        return
    gym.register(
        id=i, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT, kwargs=kwargs
    )


def register_envs() -> list[str]:
    """Register every id of `registry_env_ids` (of the registry the envs load their testbed
    from: ``$CWBP_REGISTRY`` or the repository's) and `TESTBED_ARG_ID`; returns the ids.
    Idempotent (ids already registered by this module are kept): call it again after
    adding a testbed or setting ``$CWBP_REGISTRY`` in a running process.

    ``max_episode_steps`` is left to the env: the plan length is only known once the
    dataset is read, so the env truncates itself at guide exhaustion and fills
    ``env.spec.max_episode_steps`` in from its longest plan.
    """
    ids = registry_env_ids()
    for i, testbed in ids.items():
        _register(i, {"testbed": testbed, "dataset": DEFAULT_DATASET})
    _register(TESTBED_ARG_ID, {"dataset": DEFAULT_DATASET})
    return [*ids, TESTBED_ARG_ID]


register_envs()
