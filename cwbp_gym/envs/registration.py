"""All registrations of the suite, with string entry points (Gymnasium's envs/__init__.py
style). Importing this module registers the ids and does nothing else: no dataset is read
and no model compiled until `gymnasium.make`.

>>> import gymnasium, cwbp_gym
>>> env = gymnasium.make("G1ConfinedTrack-ObstructedHole-v0")  # the shipped dataset
>>> env = gymnasium.make("G1ConfinedTrack-Hole-v0", dataset="plans.h5", dr=False)
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["DEFAULT_DATASET", "ENTRY_POINT", "ENV_IDS", "env_id", "register_envs"]

#: The shipped default dataset every id resolves when ``dataset=`` is not given
#: (an id of ``registry/datasets.toml``).
DEFAULT_DATASET = "cwbp-g1-v2"
ENTRY_POINT = "cwbp_gym.envs.g1_confined_track:G1ConfinedTrackEnv"
#: Env id -> testbed (a name of `cwbp_gym.registry.list_testbeds`).
ENV_IDS: dict[str, str] = {
    "G1ConfinedTrack-Hole-v0": "Hole",
    "G1ConfinedTrack-ObstructedHole-v0": "ObstructedHole",
    "G1ConfinedTrack-TiltedStairs-v0": "TiltedStairs",
}


def env_id(testbed: str) -> str:
    """The id of a testbed's env; ValueError naming the valid testbeds."""
    for i, t in ENV_IDS.items():
        if t == testbed:
            return i
    raise ValueError(f"no env for testbed {testbed!r}; valid: {sorted(ENV_IDS.values())}")


def register_envs() -> None:
    """Register every id (idempotent: ids already registered by this module are kept).

    ``max_episode_steps`` is left to the env: the plan length is only known once the
    dataset is read, so the env truncates itself at guide exhaustion and fills
    ``env.spec.max_episode_steps`` in from its longest plan.
    """
    for i, testbed in ENV_IDS.items():
        if i in gym.registry:
            if gym.registry[i].entry_point != ENTRY_POINT:
                raise gym.error.Error(f"{i} is already registered by {gym.registry[i].entry_point}")
            continue
        gym.register(
            id=i, entry_point=ENTRY_POINT, kwargs={"testbed": testbed, "dataset": DEFAULT_DATASET}
        )


register_envs()
