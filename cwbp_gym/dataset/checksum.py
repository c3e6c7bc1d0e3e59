"""sha256 digests, the ``FILE.sha256`` sidecar (``sha256sum`` format) and durable file ops.

`verify_checksum` hashes a file at most once per process while it is unchanged: digests are
cached by (path, device, inode, size, mtime, ctime). A file changed within `_RACY_S` of
being hashed is not cached, since a rewrite in the same filesystem clock tick can leave
size and timestamps as they were.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import time
from pathlib import Path

from cwbp_gym.errors import DatasetError

__all__ = [
    "atomic_write_text",
    "fsync_dir",
    "read_sidecar",
    "sha256_file",
    "sidecar_digest",
    "sidecar_path",
    "verify_checksum",
    "write_sidecar",
]

_BLOCK = 1 << 20
_RACY_S = 2.0  # [s] files modified this recently when hashed are not cached
_DIGESTS: dict[tuple[str, int, int, int, int, int], str] = {}  # file identity -> sha256


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(_BLOCK):
            h.update(block)
    return h.hexdigest()


def sidecar_path(path: Path) -> Path:
    """``FILE.sha256`` beside ``FILE``: where its digest is recorded."""
    return path.with_name(path.name + ".sha256")


def _cached_sha256(path: Path) -> str:
    """`sha256_file`, remembered while the file's identity and timestamps are unchanged."""
    st = os.stat(path)
    key = (str(Path(path).resolve()), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns,
           st.st_ctime_ns)  # fmt: skip
    if key in _DIGESTS:
        return _DIGESTS[key]
    digest = sha256_file(path)
    if time.time() - max(st.st_mtime, st.st_ctime) > _RACY_S:
        _DIGESTS[key] = digest
    return digest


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
    digest = sidecar_digest(path)
    if digest is None:
        side = sidecar_path(path).name
        raise DatasetError(f"{path}: no checksum sidecar {side} to verify against")
    return digest


def sidecar_digest(path: Path) -> str | None:
    """The digest recorded for `path`, None without a sidecar; DatasetError if malformed."""
    if not path.name:  # e.g. "." or "/": no file, so no sidecar either
        return None
    side = sidecar_path(path)
    try:
        text = side.read_text().split()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read checksum sidecar {side.name} ({exc})") from None
    if not text or len(text[0]) != 64 or any(c not in "0123456789abcdef" for c in text[0]):
        raise DatasetError(f"{path}: checksum sidecar {side.name} is malformed")
    return text[0]


def verify_checksum(path: Path, expected: str | None = None) -> str:
    """Check `path` against `expected` (default: its sidecar, which must exist); returns the
    digest. DatasetError naming the file on a mismatch. Cached per process (module doc)."""
    want = expected or read_sidecar(path)
    got = _cached_sha256(path)
    if got != want:
        raise DatasetError(f"{path}: checksum mismatch (expected sha256 {want}, file has {got})")
    return got
