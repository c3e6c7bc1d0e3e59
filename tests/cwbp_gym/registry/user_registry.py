"""A user's registry for tests: the shipped one plus a testbed of no paper and a sequence on
it, written as a new user would (copy the Hole and its step-over, rename, drop the paper's
C_r). Shared by the registry, env and build tests (loaded by path: pytest runs in importlib
mode)."""

from __future__ import annotations

import shutil
from pathlib import Path

from cwbp_gym.registry import registry_dir

TESTBED = "Narrow"
SEQUENCE = "narrow_step_over"
ENV_ID = f"G1ConfinedTrack-{TESTBED}-v0"


def _copy(src: Path, dst: Path, edits: list[tuple[str, str]]) -> Path:
    text = src.read_text()
    for old, new in edits:
        assert old in text, f"{old!r} not in {src}"
        text = text.replace(old, new, 1)
    dst.write_text(text)
    return dst


def make_user_registry(root: Path) -> Path:
    """Write the registry under ``root`` and return ``root``."""
    shutil.copytree(registry_dir(), root)
    _copy(
        root / "testbeds" / "Hole.toml",
        root / "testbeds" / f"{TESTBED}.toml",
        [
            ('name = "Hole"', f'name = "{TESTBED}"'),
            (
                'description = "Knee-knocker',
                "description = \"A user's door, after the knee-knocker",
            ),
            ('paper_value = 1.4  # [PAPER] §V, "Unobstructed Hole"\n', ""),
        ],
    )
    _copy(
        root / "sequences" / "hole_step_over.toml",
        root / "sequences" / f"{SEQUENCE}.toml",
        [
            ('name = "hole_step_over"', f'name = "{SEQUENCE}"'),
            ('testbed = "Hole"', f'testbed = "{TESTBED}"'),
        ],
    )
    return root


def edit(root: Path, relpath: str, old: str, new: str) -> Path:
    """Replace the first ``old`` by ``new`` in ``root / relpath``; returns that file."""
    path = root / relpath
    return _copy(path, path, [(old, new)])
