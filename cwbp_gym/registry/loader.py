"""The one loader of the registry: where it lives, what it holds, and typed loading.

Location: ``$CWBP_REGISTRY`` if set, else the ``registry/`` folder at the repository root
(next to the ``cwbp_gym`` package of an editable install). Every function also takes an
explicit ``registry`` folder (with ``testbeds/`` and ``sequences/`` inside).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import cwbp_gym
from cwbp_gym.errors import RegistryError
from cwbp_gym.registry._parse import read_toml
from cwbp_gym.registry.sequences import parse_sequence
from cwbp_gym.registry.testbeds import parse_testbed
from cwbp_gym.registry.types import Sequence, Testbed

ENV_VAR = "CWBP_REGISTRY"
Kind = Literal["testbed", "sequence"]
_FOLDER = {"testbed": "testbeds", "sequence": "sequences"}


def registry_dir(registry: str | Path | None = None) -> Path:
    """The registry folder: ``registry``, else ``$CWBP_REGISTRY``, else ``<repo>/registry``."""
    if registry is not None:
        root, why = Path(registry), "the registry argument"
    elif os.environ.get(ENV_VAR):
        root, why = Path(os.environ[ENV_VAR]), f"${ENV_VAR}"
    else:
        root = Path(cwbp_gym.__file__).resolve().parents[1] / "registry"
        why = f"the repository next to cwbp_gym (set ${ENV_VAR} for an installed package)"
    if not (root / "testbeds").is_dir():
        raise RegistryError(f"{root}: no registry here (no testbeds/ folder); from {why}")
    return root


def _names(kind: Kind, registry: str | Path | None) -> list[str]:
    return sorted(p.stem for p in (registry_dir(registry) / _FOLDER[kind]).glob("*.toml"))


def definition_path(kind: Kind, name: str, registry: str | Path | None = None) -> Path:
    """The file defining testbed or sequence ``name``; names the valid ones if unknown."""
    if kind not in _FOLDER:
        raise RegistryError(f"unknown definition kind {kind!r}; valid: {sorted(_FOLDER)}")
    path = registry_dir(registry) / _FOLDER[kind] / f"{name}.toml"
    if not path.is_file():
        raise RegistryError(f"unknown {kind} {name!r}; valid: {_names(kind, registry)}")
    return path


def definition_hash(kind: Kind, name: str, registry: str | Path | None = None) -> str:
    """sha256 of the definition file's bytes (datasets record it as provenance)."""
    return read_toml(definition_path(kind, name, registry))[1]


def list_testbeds(registry: str | Path | None = None) -> list[str]:
    """Names of all testbeds, sorted."""
    return _names("testbed", registry)


def list_sequences(testbed: str | None = None, registry: str | Path | None = None) -> list[str]:
    """Names of all sequences (of ``testbed`` only, if given), sorted."""
    names = _names("sequence", registry)
    if testbed is None:
        return names
    definition_path("testbed", testbed, registry)
    return [n for n in names if _testbed_of(n, registry) == testbed]


def _testbed_of(sequence: str, registry: str | Path | None) -> str | None:
    data = read_toml(definition_path("sequence", sequence, registry))[0]
    return data.get("testbed")


def load_testbed(name: str, registry: str | Path | None = None) -> Testbed:
    """The validated `Testbed` ``name`` (e.g. ``"Hole"``)."""
    return parse_testbed(definition_path("testbed", name, registry))


def load_sequence(
    name: str, registry: str | Path | None = None, *, knee_style: str | None = None
) -> Sequence:
    """The validated `Sequence` ``name`` with ``knee_style`` (default: the file's default)."""
    root = registry_dir(registry)
    seq = parse_sequence(definition_path("sequence", name, root), lambda t: load_testbed(t, root))
    return seq if knee_style is None else seq.with_knee_style(knee_style)
