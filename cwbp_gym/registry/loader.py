"""The one loader of the registry: what it holds, and typed loading.

Location (`registry_dir`): ``$CWBP_REGISTRY`` if set, else the ``registry/`` folder at the
repository root. Every function also takes an explicit ``registry`` folder (with
``testbeds/`` and ``sequences/`` inside). A broken file fails only the calls that need it:
listing a testbed's sequences skips (with a `RegistryWarning`) the files it cannot read.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from cwbp_gym.errors import RegistryError
from cwbp_gym.registry import _parse as P
from cwbp_gym.registry.location import FOLDERS, Kind, names, registry_dir
from cwbp_gym.registry.sequences import parse_sequence, testbed_of
from cwbp_gym.registry.testbeds import parse_testbed
from cwbp_gym.registry.types import Sequence, Testbed


def definition_path(kind: Kind, name: str, registry: str | Path | None = None) -> Path:
    """The file defining testbed or sequence ``name``; names the valid ones if unknown."""
    if kind not in FOLDERS:
        raise RegistryError(f"unknown definition kind {kind!r}; valid: {sorted(FOLDERS)}")
    folder = registry_dir(registry) / FOLDERS[kind]
    path = folder / f"{name}.toml"
    if not path.is_file():
        raise RegistryError(f"{folder}: {P.unknown_name(kind, name, names(kind, registry))}")
    return path


def definition_hash(kind: Kind, name: str, registry: str | Path | None = None) -> str:
    """sha256 of the definition file's bytes (datasets record it as provenance)."""
    return P.read_toml(definition_path(kind, name, registry))[1]


def list_testbeds(registry: str | Path | None = None) -> list[str]:
    """Names of all testbeds, sorted (their files are not read)."""
    return names("testbed", registry)


def list_sequences(testbed: str | None = None, registry: str | Path | None = None) -> list[str]:
    """Names of all sequences, sorted; with ``testbed``, those whose ``testbed`` entry names
    it. Then a file that cannot be read or names no known testbed is skipped with a
    `RegistryWarning` saying why (it belongs to no testbed; loading it raises)."""
    seqs = names("sequence", registry)
    if testbed is None:
        return seqs
    definition_path("testbed", testbed, registry)
    testbeds = list_testbeds(registry)
    out = []
    for name in seqs:
        path = definition_path("sequence", name, registry)
        try:
            data = P.read_toml(path)[0]
            if testbed_of(data, P.Ctx(path), testbeds) == testbed:
                out.append(name)
        except RegistryError as exc:
            warnings.warn(P.RegistryWarning(f"{exc} (skipped)"), stacklevel=2)
    return out


def load_testbed(name: str, registry: str | Path | None = None) -> Testbed:
    """The validated `Testbed` ``name`` (e.g. ``"Hole"``)."""
    return parse_testbed(definition_path("testbed", name, registry))


def load_sequence(
    name: str, registry: str | Path | None = None, *, knee_style: str | None = None
) -> Sequence:
    """The validated `Sequence` ``name`` with ``knee_style`` (default: the file's default)."""
    root = registry_dir(registry)
    path = definition_path("sequence", name, root)
    seq = parse_sequence(path, lambda t: load_testbed(t, root), list_testbeds(root))
    return seq if knee_style is None else seq.with_knee_style(knee_style)
