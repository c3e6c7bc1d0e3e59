"""The array namespace of the MDP terms: every term is written once over NumPy's and
torch's common API and a leading batch shape ``(...)``, so that the single env (NumPy,
no batch dimension) and the batched env (torch, ``(num_envs, ...)`` on its device) run
the same definition."""

from __future__ import annotations

import sys
from types import ModuleType
from typing import Any

import numpy as np

__all__ = ["namespace", "relu"]


def namespace(x: Any) -> ModuleType:
    """``torch`` for a torch tensor, else ``numpy`` (torch is never imported here)."""
    if type(x).__module__.startswith("torch"):
        return sys.modules["torch"]
    return np


def relu(x: Any) -> Any:
    """``max(x, 0)`` elementwise, for both namespaces (cheaper than ``clip`` on small
    NumPy arrays)."""
    return x * (x > 0.0)
