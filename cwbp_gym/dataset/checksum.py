"""sha256 digests, the ``FILE.sha256`` sidecar (``sha256sum`` format) and durable file ops."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from cwbp_gym.errors import DatasetError

__all__ = [
    "atomic_write_text",
    "fsync_dir",
    "read_sidecar",
    "sha256_file",
    "sidecar_path",
    "verify_checksum",
    "write_sidecar",
]

_BLOCK = 1 << 20


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(_BLOCK):
            h.update(block)
    return h.hexdigest()


def sidecar_path(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def fsync_dir(folder: Path) -> None:
    """Make a rename or file creation in `folder` durable (no-op where unsupported)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: Path, text: str) -> None:
    """Write `text` to a temp file beside `path`, fsync, `os.replace`, fsync the folder."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def write_sidecar(path: Path, digest: str) -> Path:
    """Record `digest` for `path` in ``path.sha256``; returns the sidecar's path."""
    side = sidecar_path(path)
    atomic_write_text(side, f"{digest}  {path.name}\n")
    return side


def read_sidecar(path: Path) -> str:
    """The digest recorded for `path`; DatasetError if the sidecar is missing or malformed."""
    side = sidecar_path(path)
    try:
        text = side.read_text().split()
    except OSError:
        raise DatasetError(f"{path}: no checksum sidecar {side.name} to verify against") from None
    if not text or len(text[0]) != 64 or any(c not in "0123456789abcdef" for c in text[0]):
        raise DatasetError(f"{path}: checksum sidecar {side.name} is malformed")
    return text[0]


def verify_checksum(path: Path, expected: str | None = None) -> str:
    """Check `path` against `expected` (default: its sidecar); returns the digest."""
    want = expected or read_sidecar(path)
    got = sha256_file(path)
    if got != want:
        raise DatasetError(f"{path}: checksum mismatch (expected sha256 {want}, file has {got})")
    return got
