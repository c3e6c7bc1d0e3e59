"""The Gymnasium suite `G1ConfinedTrack-<Hole,ObstructedHole,TiltedStairs>-v0` (paper §IV-E).

Modules: `registration` (ids, default dataset), `config` (frozen configs), `scene`, `base`,
`g1_confined_track` (the env and its documentation page), MDP terms as pure functions in
`actions`, `observations`, `rewards`, `terminations`, `randomize`; `devdata` writes small
development datasets. Heavy modules load on first attribute access.
"""

from __future__ import annotations

from cwbp_gym.envs.registration import DEFAULT_DATASET, ENV_IDS, env_id
from cwbp_gym.lazy import lazy_exports

__all__ = [
    "DEFAULT_DATASET",
    "ENV_IDS",
    "G1ConfinedTrackEnv",
    "TrackConfig",
    "env_id",
    "make_config",
]

_LAZY = {
    "G1ConfinedTrackEnv": "cwbp_gym.envs.g1_confined_track",
    "TrackConfig": "cwbp_gym.envs.config",
    "make_config": "cwbp_gym.envs.config",
}


__getattr__ = lazy_exports(__name__, _LAZY)
