"""Published datasets: ``registry/datasets.toml``, name resolution and the download cache.

`resolve_dataset` is the one place a dataset source (registry name or path) becomes a local
file and the sha256 it must have; every reader and entry point goes through it.

Each ``[[dataset]]`` entry has: ``name`` (without version), ``version`` (int >= 1),
``sha256`` (hex), ``size`` [bytes], ``path`` (relative to the folder holding ``registry/``)
and/or ``url`` (``https://``, ``http://`` or ``file://``), ``description``.
A dataset id is ``name-vN``; a bare ``name`` means its highest version. Downloads land in
``$CWBP_CACHE_DIR``, else ``$XDG_CACHE_HOME/cwbp``, else ``~/.cache/cwbp``, under
``datasets/``; they are streamed to a temp file, checked (size, sha256) and only then
renamed into place, so a failed or mismatching download leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from cwbp_gym.dataset.checksum import fsync_dir, sidecar_digest, write_sidecar
from cwbp_gym.errors import DatasetError, MissingDependencyError, RegistryError

try:
    import tomllib
except ImportError:  # Python 3.10
    try:
        import tomli as tomllib
    except ImportError:
        tomllib = None  # type: ignore[assignment]

__all__ = [
    "DatasetEntry",
    "ResolvedDataset",
    "cache_dir",
    "default_registry_path",
    "load_registry",
    "resolve_dataset",
]

_REQUIRED = ("name", "version", "sha256", "size", "description")


@dataclass(frozen=True, kw_only=True)
class DatasetEntry:
    name: str
    version: int
    sha256: str
    size: int  # [bytes]
    description: str
    path: Path | None  # absolute, resolved against the registry's root folder
    url: str | None

    @property
    def id(self) -> str:
        return f"{self.name}-v{self.version}"


def default_registry_path() -> Path:
    """``$CWBP_DATASET_REGISTRY`` or ``registry/datasets.toml`` beside the packages."""
    env = os.environ.get("CWBP_DATASET_REGISTRY")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "registry" / "datasets.toml"


def cache_dir() -> Path:
    """Folder for downloaded datasets (not created here)."""
    if env := os.environ.get("CWBP_CACHE_DIR"):
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "cwbp"


def load_registry(path: Path | None = None) -> dict[str, DatasetEntry]:
    """Entries by id ``name-vN``; RegistryError naming the file, entry and fault."""
    path = path or default_registry_path()
    if tomllib is None:
        raise MissingDependencyError("reading datasets.toml on Python 3.10 needs `tomli`")
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise RegistryError(f"{path}: cannot read dataset registry ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise RegistryError(f"{path}: invalid TOML ({exc})") from None
    entries: dict[str, DatasetEntry] = {}
    for i, raw in enumerate(data.get("dataset", [])):
        where = f"{path}: [[dataset]] #{i + 1} ({raw.get('name', '?')})"
        missing = [k for k in _REQUIRED if k not in raw]
        if missing or not (raw.get("path") or raw.get("url")):
            raise RegistryError(f"{where}: missing {missing or ['path or url']}")
        sha = str(raw["sha256"]).lower()
        if len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha):
            raise RegistryError(f"{where}: sha256 must be 64 hex digits")
        if not isinstance(raw["version"], int) or raw["version"] < 1:
            raise RegistryError(f"{where}: version must be an integer >= 1")
        entry = DatasetEntry(
            name=str(raw["name"]),
            version=raw["version"],
            sha256=sha,
            size=int(raw["size"]),
            description=str(raw["description"]),
            path=(path.resolve().parents[1] / raw["path"]) if raw.get("path") else None,
            url=raw.get("url"),
        )
        if entry.id in entries:
            raise RegistryError(f"{where}: duplicate dataset id {entry.id}")
        entries[entry.id] = entry
    return entries


@dataclass(frozen=True)
class ResolvedDataset:
    """A dataset source located on disk.

    ``sha256`` is the digest the file must have: the registry entry's for a name, else the
    one in the ``FILE.sha256`` sidecar beside the file, else None (nothing to verify).
    ``name`` is the registry id ``name-vN`` the source resolved through (None for a path).
    """

    path: Path
    sha256: str | None
    name: str | None = None


def _looks_like_path(source: str) -> bool:
    return source.endswith((".h5", ".hdf5")) or os.sep in source or "/" in source


def resolve_dataset(
    source: str | os.PathLike[str] | ResolvedDataset, *, registry: Path | None = None
) -> ResolvedDataset:
    """A registry name (``name-vN``, or ``name`` for its highest version) or a local path ->
    the file and its expected sha256 (see `ResolvedDataset`); a `ResolvedDataset` is
    returned as is.

    A name whose entry has only a URL is downloaded into the cache first (size and sha256
    checked). Nothing is hashed here: readers verify ``sha256`` when they open the file.
    DatasetError for an unknown name or a malformed sidecar; RegistryError for a broken
    registry file.
    """
    if isinstance(source, ResolvedDataset):
        return source
    text = os.fspath(source)
    if isinstance(source, os.PathLike) or _looks_like_path(text) or Path(text).is_file():
        return ResolvedDataset(Path(text), sidecar_digest(Path(text)))
    entries = load_registry(registry)
    entry = entries.get(text)
    if entry is None:
        versions = sorted((e for e in entries.values() if e.name == text), key=lambda e: e.version)
        if not versions:
            raise DatasetError(
                f"{text}: neither a file nor a published dataset; "
                f"published: {sorted(entries) or 'none'}"
            )
        entry = versions[-1]
    if entry.path is not None and entry.path.is_file():
        return ResolvedDataset(entry.path, entry.sha256, entry.id)
    if entry.url is None:
        raise DatasetError(f"{entry.path}: dataset {entry.id} is not present and has no URL")
    target = cache_dir() / "datasets" / f"{entry.id}.h5"
    if not (target.is_file() and target.stat().st_size == entry.size):
        download(entry, target)
    return ResolvedDataset(target, entry.sha256, entry.id)


def download(entry: DatasetEntry, target: Path) -> Path:
    """Fetch `entry.url` to `target` atomically, checking size and sha256 on the way."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".part")
    h, n = hashlib.sha256(), 0
    try:
        with os.fdopen(fd, "wb") as out:
            try:
                with urllib.request.urlopen(entry.url, timeout=60) as resp:
                    while block := resp.read(1 << 20):
                        h.update(block)
                        n += len(block)
                        out.write(block)
            except OSError as exc:
                raise DatasetError(f"{entry.url}: download of {entry.id} failed ({exc})") from None
            out.flush()
            os.fsync(out.fileno())
        if n != entry.size or h.hexdigest() != entry.sha256:
            raise DatasetError(
                f"{entry.url}: download of {entry.id} does not match the registry "
                f"(size {n} vs {entry.size}, sha256 {h.hexdigest()} vs {entry.sha256})"
            )
        os.replace(tmp, target)
        fsync_dir(target.parent)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    write_sidecar(target, entry.sha256)
    return target
