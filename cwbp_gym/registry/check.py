"""Load the whole registry at once, keeping what loads and reporting what does not: the
view of `cwbp-gym testbeds` and `cwbp-gym list`, where one broken file must not hide the
others."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

from cwbp_gym.errors import RegistryError
from cwbp_gym.registry.loader import definition_path, list_sequences, list_testbeds
from cwbp_gym.registry.location import FOLDERS, Kind, registry_dir
from cwbp_gym.registry.sequences import parse_sequence
from cwbp_gym.registry.testbeds import parse_testbed
from cwbp_gym.registry.types import Sequence, Testbed

__all__ = ["RegistryCheck", "check_registry"]


@dataclass(frozen=True, kw_only=True, eq=False)
class RegistryCheck:
    """Every definition of one registry folder: loaded, broken, or loaded with warnings."""

    root: Path
    testbeds: dict[str, Testbed]  # those that load, by name
    sequences: dict[str, Sequence]  # those that load (their testbed too), by name
    broken: dict[Path, str] = field(default_factory=dict)  # file -> its RegistryError
    warnings: tuple[str, ...] = ()  # RegistryWarnings raised while loading

    def sequences_of(self, testbed: str) -> list[str]:
        """Names of the loaded sequences on ``testbed``, sorted."""
        return sorted(n for n, s in self.sequences.items() if s.testbed == testbed)

    def broken_names(self, kind: Kind) -> list[str]:
        """Names of the testbeds or sequences whose file does not load, sorted."""
        return sorted(p.stem for p in self.broken if p.parent.name == FOLDERS[kind])

    def report(self) -> list[str]:
        """One line per broken file (its error) and per warning; empty when all is well."""
        return [f"broken: {m}" for m in self.broken.values()] + [
            f"warning: {w}" for w in self.warnings
        ]


def check_registry(registry: str | Path | None = None) -> RegistryCheck:
    """Load every testbed and sequence of the registry; faults are collected per file (a
    sequence on a broken testbed is broken too), never raised. `RegistryError` only if
    there is no registry folder at all."""
    root = registry_dir(registry)
    testbeds: dict[str, Testbed] = {}
    sequences: dict[str, Sequence] = {}
    broken: dict[Path, str] = {}
    names = list_testbeds(root)

    def testbed(name: str) -> Testbed:
        if name not in testbeds:  # the sequence names a broken testbed: say which file
            raise RegistryError(broken[definition_path("testbed", name, root)])
        return testbeds[name]

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for name in names:
            path = definition_path("testbed", name, root)
            try:
                testbeds[name] = parse_testbed(path)
            except RegistryError as exc:
                broken[path] = str(exc)
        for name in list_sequences(registry=root):
            path = definition_path("sequence", name, root)
            try:
                sequences[name] = parse_sequence(path, testbed, names)
            except RegistryError as exc:
                broken[path] = str(exc)
    notes = tuple(dict.fromkeys(str(w.message) for w in caught))
    return RegistryCheck(
        root=root, testbeds=testbeds, sequences=sequences, broken=broken, warnings=notes
    )
