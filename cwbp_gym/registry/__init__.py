"""Testbeds and contact sequences: declarative TOML under ``registry/``, read by one loader.

>>> from cwbp_gym.registry import load_testbed, load_sequence
>>> hole = load_testbed("Hole")
>>> seq = load_sequence("hole_step_over", knee_style="forward")

Format: ``registry/README.md``. Location: `registry_dir` (``$CWBP_REGISTRY`` overrides).
"""

from __future__ import annotations

from cwbp_gym.registry.loader import (
    ENV_VAR,
    definition_hash,
    definition_path,
    list_sequences,
    list_testbeds,
    load_sequence,
    load_testbed,
    registry_dir,
)
from cwbp_gym.registry.types import (
    FLOOR,
    FRAME_GROUPS,
    ConfinementSpec,
    ContactSurface,
    ContactTarget,
    FreeRegion,
    Goal,
    KneeStyle,
    NominalStart,
    Obstacle,
    Phase,
    RenderView,
    Sequence,
    SpawnDomain,
    Station,
    Testbed,
)

__all__ = [
    "ENV_VAR",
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
    "definition_hash",
    "definition_path",
    "list_sequences",
    "list_testbeds",
    "load_sequence",
    "load_testbed",
    "registry_dir",
]
