"""Testbeds and contact sequences: declarative TOML under ``registry/``, read by one loader.

>>> from cwbp_gym.registry import load_testbed, load_sequence
>>> hole = load_testbed("Hole")
>>> seq = load_sequence("hole_step_over", knee_style="forward")

Format: ``registry/README.md``. Location: `registry_dir` (``$CWBP_REGISTRY`` overrides).
Importing this package reads nothing and imports only `location` (names from directory
listings, used by env registration); the loader and the types load on first access.
"""

from __future__ import annotations

from cwbp_gym.lazy import lazy_exports
from cwbp_gym.registry.location import ENV_VAR as ENV_VAR
from cwbp_gym.registry.location import registry_dir as registry_dir

_TYPES = (
    "FLOOR",
    "FRAME_GROUPS",
    "ConfinementSpec",
    "ContactSurface",
    "ContactTarget",
    "FreeRegion",
    "Goal",
    "KneeStyle",
    "NominalStart",
    "Obstacle",
    "Phase",
    "RenderView",
    "Sequence",
    "SpawnDomain",
    "Station",
    "Testbed",
)
_LOADER = (
    "definition_hash",
    "definition_path",
    "list_sequences",
    "list_testbeds",
    "load_sequence",
    "load_testbed",
)
#: Lazily loaded name -> its module.
_LAZY: dict[str, str] = {
    **dict.fromkeys(_TYPES, "cwbp_gym.registry.types"),
    **dict.fromkeys(_LOADER, "cwbp_gym.registry.loader"),
    "RegistryCheck": "cwbp_gym.registry.check",
    "check_registry": "cwbp_gym.registry.check",
    "RegistryWarning": "cwbp_gym.registry._parse",
}

__all__ = sorted(["ENV_VAR", "registry_dir", *_LAZY])
__getattr__ = lazy_exports(__name__, _LAZY)
