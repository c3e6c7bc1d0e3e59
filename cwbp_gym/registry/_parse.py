"""Strict TOML field readers: every fault is a `RegistryError` naming file, entry and fault;
doubtful but valid content is a `RegistryWarning` of the same form."""

from __future__ import annotations

import hashlib
import math
import tomllib
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cwbp_gym.errors import RegistryError
from cwbp_gym.registry.location import closest, did_you_mean

_MISSING = object()


class RegistryWarning(UserWarning):
    """A registry file loads but looks wrong (e.g. an obstacle floating free of support)."""


@dataclass(frozen=True)
class Ctx:
    """Where a value comes from: the file and the dotted entry inside it."""

    path: Path
    entry: str = ""

    def at(self, key: str | int) -> Ctx:
        key = f"[{key}]" if isinstance(key, int) else str(key)
        sep = "" if not self.entry or key.startswith("[") else "."
        return Ctx(self.path, f"{self.entry}{sep}{key}")

    def message(self, fault: str) -> str:
        where = f" [{self.entry}]" if self.entry else ""
        return f"{self.path}:{where} {fault}"

    def error(self, fault: str) -> RegistryError:
        return RegistryError(self.message(fault))

    def warn(self, fault: str) -> None:
        warnings.warn(RegistryWarning(self.message(fault)), stacklevel=2)


def unknown_name(kind: str, name: str, valid: Iterable[str], of: str = "") -> str:
    """The fault "unknown <kind> 'name'<of>; valid: [...]", with the closest valid name."""
    names = sorted(valid)
    return f"unknown {kind} {name!r}{of}; valid: {names}{did_you_mean(name, names)}"


def read_toml(path: Path) -> tuple[dict[str, Any], str]:
    """Parsed file and the sha256 hex digest of its bytes."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RegistryError(f"{path}: cannot read ({exc.strerror})") from exc
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RegistryError(f"{path}: not valid TOML ({exc})") from exc
    return data, hashlib.sha256(raw).hexdigest()


def check_keys(table: dict[str, Any], ctx: Ctx, required: set[str], optional: set[str]) -> None:
    """Fault on any key not in ``required | optional`` (naming the closest allowed key not
    given: a misspelt key is reported as itself, not as the key it misses), then on a missing
    required key."""
    allowed = required | optional
    unknown = sorted(set(table) - allowed)
    if unknown:
        free = allowed - set(table)
        if len(unknown) == 1:
            hint = did_you_mean(unknown[0], free)
        else:
            hints = [f"{k!r} for {u!r}" for u in unknown if (k := closest(u, free))]
            hint = f" (did you mean {', '.join(hints)}?)" if hints else ""
        raise ctx.error(f"unknown key(s) {unknown}{hint}; allowed: {sorted(allowed)}")
    missing = sorted(required - set(table))
    if missing:
        raise ctx.error(f"missing key(s) {missing}")


def table(parent: dict[str, Any], key: str, ctx: Ctx, default: Any = _MISSING) -> dict[str, Any]:
    v = parent.get(key, default)
    if v is _MISSING:
        raise ctx.error(f"missing table {key!r}")
    if not isinstance(v, dict):
        raise ctx.at(key).error(f"must be a table, got {type(v).__name__}")
    return v


def string(parent: dict[str, Any], key: str, ctx: Ctx, default: Any = _MISSING) -> str:
    v = parent.get(key, default)
    if v is _MISSING:
        raise ctx.error(f"missing key {key!r}")
    if not isinstance(v, str):
        raise ctx.at(key).error(f"must be a string, got {v!r}")
    return v


def number(
    parent: dict[str, Any], key: str, ctx: Ctx, default: Any = _MISSING, *, positive: bool = False
) -> float:
    v = parent.get(key, default)
    if v is _MISSING:
        raise ctx.error(f"missing key {key!r}")
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ctx.at(key).error(f"must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise ctx.at(key).error(f"must be > 0, got {v!r}")
    return float(v)


def array(
    parent: dict[str, Any],
    key: str,
    ctx: Ctx,
    shape: tuple[int | None, ...],
    default: Any = _MISSING,
) -> np.ndarray:
    """A numeric array of ``shape`` (None: any length >= 1), read-only."""
    v = parent.get(key, default)
    if v is _MISSING:
        raise ctx.error(f"missing key {key!r}")
    try:
        arr = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ctx.at(key).error(f"must be numbers of shape {shape}, got {v!r}") from None
    ok = arr.ndim == len(shape) and all(
        s is None or s == n for s, n in zip(shape, arr.shape, strict=False)
    )
    if not ok or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ctx.at(key).error(f"must be finite numbers of shape {shape}, got {v!r}")
    arr.setflags(write=False)
    return arr


def interval(parent: dict[str, Any], key: str, ctx: Ctx) -> tuple[float, float]:
    lo, hi = array(parent, key, ctx, (2,))
    if not lo <= hi:
        raise ctx.at(key).error(f"must be [lo, hi] with lo <= hi, got {[lo, hi]}")
    return float(lo), float(hi)


def string_list(
    parent: dict[str, Any], key: str, ctx: Ctx, default: Any = _MISSING
) -> tuple[str, ...]:
    v = parent.get(key, default)
    if v is _MISSING:
        raise ctx.error(f"missing key {key!r}")
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
        raise ctx.at(key).error(f"must be a list of strings, got {v!r}")
    if len(set(v)) != len(v):
        raise ctx.at(key).error(f"has duplicates: {v!r}")
    return tuple(v)


def table_list(parent: dict[str, Any], key: str, ctx: Ctx) -> list[dict[str, Any]]:
    """An array of tables (``[[key]]``); absent means empty."""
    v = parent.get(key, [])
    if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
        raise ctx.at(key).error("must be an array of tables ([[...]])")
    return v


def unit(vec: np.ndarray, ctx: Ctx) -> np.ndarray:
    n = float(np.linalg.norm(vec))
    if n < 1e-9:
        raise ctx.error(f"zero vector {vec.tolist()} where a direction is needed")
    out = vec / n
    out.setflags(write=False)
    return out


def frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    return arr
