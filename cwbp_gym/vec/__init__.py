"""The batched `G1ConfinedTrack-*` task: many worlds stepped together on one device.

`G1ConfinedTrackVecEnv` (module `env`) is the task; physics backends in `backends`
(`mujoco.batch`, CPU) and `warp_backend` (MuJoCo Warp, GPU or CPU device); the stacked
references in `plans`; Gymnasium's vector API in `gym_vector` (the ids'
``vector_entry_point``); rsl-rl's `VecEnv` is `cwbp_gym.wrappers.rsl_rl.RslRlBatchedVecEnv`.
Heavy modules load on first attribute access.
"""

from __future__ import annotations

from cwbp_gym.lazy import lazy_exports

__all__ = ["G1ConfinedTrackVecEnv", "G1ConfinedTrackVectorEnv"]

_LAZY = {
    "G1ConfinedTrackVecEnv": "cwbp_gym.vec.env",
    "G1ConfinedTrackVectorEnv": "cwbp_gym.vec.gym_vector",
}

__getattr__ = lazy_exports(__name__, _LAZY)
