"""Where the registry lives and which names it holds: directory listings only, so that env
registration at import stays cheap (no TOML read, no NumPy or MuJoCo import).

Location: ``$CWBP_REGISTRY`` if set, else the ``registry/`` folder at the repository root
(next to the ``cwbp_gym`` package of an editable install).
"""

from __future__ import annotations

import difflib
import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

from cwbp_gym.errors import RegistryError

__all__ = [
    "ENV_VAR",
    "FOLDERS",
    "NAME_PATTERN",
    "Kind",
    "closest",
    "did_you_mean",
    "names",
    "registry_dir",
]

ENV_VAR = "CWBP_REGISTRY"
Kind = Literal["testbed", "sequence"]
#: Sub-folder of each kind of definition.
FOLDERS: dict[str, str] = {"testbed": "testbeds", "sequence": "sequences"}
#: Testbed names: each becomes part of an env id (``G1ConfinedTrack-<Name>-v0``), so a letter
#: then letters, digits and underscores.
NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def registry_dir(registry: str | Path | None = None) -> Path:
    """The registry folder: ``registry``, else ``$CWBP_REGISTRY``, else ``<repo>/registry``."""
    if registry is not None:
        root, why = Path(registry), "the registry argument"
    elif os.environ.get(ENV_VAR):
        root, why = Path(os.environ[ENV_VAR]), f"${ENV_VAR}"
    else:
        root = Path(__file__).resolve().parents[2] / "registry"
        why = f"the repository next to cwbp_gym (set ${ENV_VAR} for an installed package)"
    if not (root / "testbeds").is_dir():
        raise RegistryError(f"{root}: no registry here (no testbeds/ folder); from {why}")
    return root


def names(kind: Kind, registry: str | Path | None = None) -> list[str]:
    """Sorted stems of the ``*.toml`` files of one kind (the files are not read)."""
    return sorted(p.stem for p in (registry_dir(registry) / FOLDERS[kind]).glob("*.toml"))


def closest(name: str, valid: Iterable[str]) -> str | None:
    """The name of ``valid`` closest to ``name`` (difflib ratio >= 0.6), if any."""
    close = difflib.get_close_matches(name, sorted(valid), n=1, cutoff=0.6)
    return close[0] if close else None


def did_you_mean(name: str, valid: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``valid`` to ``name``, else ``""``."""
    c = closest(name, valid)
    return f" (did you mean {c!r}?)" if c else ""
