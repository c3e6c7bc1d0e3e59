"""Registry test fixtures: a writable copy of the registry to break on purpose."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from cwbp_gym.registry import registry_dir


@pytest.fixture
def registry_copy(tmp_path: Path) -> Path:
    """A copy of the repository's registry (testbeds/ and sequences/) under ``tmp_path``."""
    root = tmp_path / "registry"
    shutil.copytree(registry_dir(), root)
    return root


@pytest.fixture
def mutate(registry_copy: Path) -> Callable[[str, str, str], Path]:
    """``mutate(relpath, old, new)``: replace the first ``old`` by ``new`` in a copied file."""

    def _mutate(relpath: str, old: str, new: str) -> Path:
        path = registry_copy / relpath
        text = path.read_text()
        assert old in text, f"{old!r} not in {relpath}"
        path.write_text(text.replace(old, new, 1))
        return registry_copy

    return _mutate
