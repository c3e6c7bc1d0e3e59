"""Policies from checkpoint files, for `cwbp_gym.evaluate`: rsl-rl runner checkpoints,
SB3 ``.zip`` files and TorchScript exports, checked against the env's sizes.

**Checkpoints from others.** Opening a checkpoint never runs code it holds unless
``trust_checkpoint`` (``--trust-checkpoint``) says so:

- rsl-rl runner checkpoints (``model_<iteration>.pt``): safe. They load with
  ``torch.load(weights_only=True)`` (tensors, numbers, strings, lists, dicts); a file
  that needs more is refused (`CheckpointError`), never unpickled.
- SB3 ``.zip``: safe as read here. The file's pickled settings (cloudpickle, which can
  run code) are skipped: an `ActorCriticPolicy` (MlpPolicy) is rebuilt from the plain
  copies SB3 writes beside them, with the weights loaded as data. Another policy class,
  or a setting that exists only pickled, is refused. One warning line says so.
- TorchScript exports (rsl-rl's ``policy.pt``): a program, with no data-only load:
  refused; evaluate the runner checkpoint it came from instead.

With ``trust_checkpoint`` the refused files load the usual way (``weights_only=False``,
``PPO.load``, ``torch.jit.load``), after a one-line warning: only for files whose author
you trust. Datasets are data (HDF5 arrays, JSON attributes) and need no such care.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import re
import sys
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cwbp_gym.errors import CwbpError

__all__ = ["CheckpointError", "Policy", "load_policy"]

Policy = Callable[[np.ndarray], np.ndarray]  # (n_policy,) float32 -> (nu,) residual


class CheckpointError(CwbpError):
    """A policy checkpoint is unreadable or does not fit the env (observation/action size)."""


def _check_sizes(kind: str, path: Path, obs: int, act: int, env_obs: int, env_act: int) -> None:
    if obs != env_obs:
        raise CheckpointError(
            f"{kind} checkpoint {path} expects a policy observation of size {obs}, but the env's "
            f"policy observation has size {env_obs}: it was trained on another env version or "
            "observation config"
        )
    if act != env_act:
        msg = f"{kind} checkpoint {path} outputs {act} actions, the env takes {env_act}"
        raise CheckpointError(msg)


TRUST_HINT = "pass --trust-checkpoint (trust_checkpoint=True) only if you trust its author"
#: Activations an SB3 policy may name (by the repr SB3 writes); any other is refused.
_SB3_ACTIVATIONS = ("ELU", "GELU", "LeakyReLU", "ReLU", "SiLU", "Sigmoid", "Softplus", "Tanh")


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def _rsl_rl_actor(path: Path, state: dict, env_obs: int, env_act: int) -> Policy:
    import torch
    from rsl_rl.modules import MLP, EmpiricalNormalization

    sd = state["actor_state_dict"]
    weights = [k for k in sd if k.startswith("mlp.") and k.endswith(".weight")]
    weights.sort(key=lambda k: int(k.split(".")[1]))
    dims = [int(sd[k].shape[1]) for k in weights] + [int(sd[weights[-1]].shape[0])]
    _check_sizes("rsl-rl", path, dims[0], dims[-1], env_obs, env_act)
    cfg_file = path.parent / "train_config.json"  # written by examples/train_rsl_rl.py
    cfg = json.loads(cfg_file.read_text())["actor"] if cfg_file.exists() else {}
    mlp = MLP(dims[0], dims[-1], dims[1:-1], cfg.get("activation", "elu"))
    mlp.load_state_dict({k[4:]: v for k, v in sd.items() if k.startswith("mlp.")})
    norm: torch.nn.Module = torch.nn.Identity()
    if "obs_normalizer._mean" in sd:
        norm = EmpiricalNormalization(dims[0])
        norm.load_state_dict({k[15:]: v for k, v in sd.items() if k.startswith("obs_normalizer.")})
    return _torch_policy(torch.nn.Sequential(norm, mlp).eval())


def _torch_policy(net: Any) -> Policy:
    import torch

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return net(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()

    return act


def _is_torchscript(path: Path) -> bool:
    """TorchScript archives are zips with a ``code/`` folder; `torch.save` files have none."""
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as z:
        return any("/code/" in n for n in z.namelist())


def _refused_content(exc: pickle.UnpicklingError) -> str:
    """What `torch.load(weights_only=True)` objected to, e.g. "Unsupported global: GLOBAL
    io.open was not an allowed global by default"."""
    found = re.search(r"WeightsUnpickler error:\s*(.+)", str(exc))
    return found.group(1).split(". Please")[0].strip() if found else str(exc).splitlines()[0]


def _load_rsl_rl(path: Path, env_obs: int, env_act: int, trust: bool) -> Policy:
    """An rsl-rl runner checkpoint, loaded as data (``weights_only=True``) unless ``trust``."""
    import torch

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if not trust:
            raise CheckpointError(
                f"{path} holds more than tensors, numbers and dicts ({_refused_content(exc)}): "
                "opening it would unpickle objects, which can run any code. Evaluate an "
                f"rsl-rl runner checkpoint (model_<iteration>.pt) instead, or {TRUST_HINT}"
            ) from None
        _warn(f"{path}: unpickling it in full (--trust-checkpoint); this can run its code")
        state = torch.load(path, map_location="cpu", weights_only=False)
    except (RuntimeError, EOFError) as exc:
        raise CheckpointError(f"{path} is not a readable torch checkpoint: {exc}") from None
    if not isinstance(state, dict) or "actor_state_dict" not in state:
        raise CheckpointError(f"{path} is not an rsl-rl checkpoint (no 'actor_state_dict')")
    return _rsl_rl_actor(path, state, env_obs, env_act)


def _load_torchscript(path: Path, env_obs: int, env_act: int, trust: bool) -> Policy:
    """A TorchScript export (rsl-rl's ``export_policy_to_jit``), only with ``trust``."""
    import torch

    if not trust:
        raise CheckpointError(
            f"{path} is a TorchScript export: a program that runs its own code when loaded "
            "and called, and TorchScript has no data-only load. Evaluate the rsl-rl runner "
            f"checkpoint it was exported from (model_<iteration>.pt) instead, or {TRUST_HINT}"
        )
    _warn(f"{path} is TorchScript, which can run code on this machine (--trust-checkpoint)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit in torch 2.13
        net = torch.jit.load(str(path), map_location="cpu").eval()
    w = next(p for p in net.parameters() if p.ndim == 2)
    _check_sizes("TorchScript", path, int(w.shape[1]), env_act, env_obs, env_act)
    return _torch_policy(net)


def _load_sb3(path: Path, env_obs: int, env_act: int, trust: bool) -> Policy:
    """An SB3 PPO ``.zip``: rebuilt from data (`_sb3_as_data`), or ``PPO.load`` with ``trust``."""
    if not trust:
        _warn(
            f"{path}: SB3 .zip files can carry pickled code; reading only its weights and "
            "plain settings, nothing is unpickled"
        )
        return _sb3_as_data(path, env_obs, env_act)
    _warn(f"{path}: unpickling its SB3 settings (--trust-checkpoint); this can run their code")
    from stable_baselines3 import PPO

    model = PPO.load(path, device="cpu")
    _check_sizes("SB3", path, int(np.prod(model.observation_space.shape)),
                 int(np.prod(model.action_space.shape)), env_obs, env_act)  # fmt: skip
    return lambda obs: model.predict(obs, deterministic=True)[0]


def _sb3_as_data(path: Path, env_obs: int, env_act: int) -> Policy:
    """SB3's `ActorCriticPolicy` built from the file's JSON settings (SB3 stores a plain
    copy of each pickled one) with ``policy.pth`` loaded ``weights_only``."""
    import torch
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy

    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
            weights = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu",
                                 weights_only=True)  # fmt: skip
    except (KeyError, ValueError, zipfile.BadZipFile, pickle.UnpicklingError) as exc:
        raise CheckpointError(f"{path} is not a readable SB3 model file: {exc}") from None
    obs, act = (int(np.prod(data.get(k, {}).get("_shape", [0])))
                for k in ("observation_space", "action_space"))  # fmt: skip
    _check_sizes("SB3", path, obs, act, env_obs, env_act)
    net = ActorCriticPolicy(
        spaces.Box(-np.inf, np.inf, (obs,), np.float32),  # a flat Box: no preprocessing
        spaces.Box(-1.0, 1.0, (act,), np.float32),  # G1ConfinedTrack's action range
        lambda _: 0.0,  # learning-rate schedule: no training here
        use_sde=bool(data.get("use_sde", False)),
        **_sb3_policy_kwargs(path, data),
    )
    try:
        net.load_state_dict(weights)
    except RuntimeError as exc:
        raise CheckpointError(f"SB3 checkpoint {path}: weights do not fit: {exc}") from None
    net.set_training_mode(False)
    return lambda o: net.predict(o, deterministic=True)[0]


def _sb3_policy_kwargs(path: Path, data: dict[str, Any]) -> dict[str, Any]:
    """The policy's keyword arguments from their plain copies; `CheckpointError` for a
    policy class other than ActorCriticPolicy or a value that exists only pickled."""
    import torch

    init = str(data.get("policy_class", {}).get("__init__", ""))
    if not init.startswith("<function ActorCriticPolicy.__init__"):
        raise CheckpointError(
            f"SB3 checkpoint {path}: its policy class is not ActorCriticPolicy (MlpPolicy), "
            f"the one policy rebuilt here without unpickling; {TRUST_HINT}"
        )
    acts = {f"<class 'torch.nn.modules.activation.{n}'>": getattr(torch.nn, n)
            for n in _SB3_ACTIVATIONS}  # fmt: skip
    kwargs: dict[str, Any] = {}
    for key, value in data.get("policy_kwargs", {}).items():
        if key in (":type:", ":serialized:"):
            continue
        if key == "activation_fn" and value in acts:
            kwargs[key] = acts[value]
        elif isinstance(value, str):  # the repr of a pickled object (a class, a function)
            raise CheckpointError(
                f"SB3 checkpoint {path}: policy_kwargs[{key!r}] = {value} exists only "
                f"pickled, which can run code; {TRUST_HINT}"
            )
        else:
            kwargs[key] = value
    return kwargs


def load_policy(
    policy: str | os.PathLike[str] | Policy,
    env_obs: int,
    env_act: int,
    *,
    trust_checkpoint: bool = False,
) -> Policy:
    """A callable ``obs -> action`` from ``"zero"``, an SB3 ``.zip``, an rsl-rl ``.pt``
    (runner checkpoint or TorchScript export) or a callable. Raises `CheckpointError` when
    the checkpoint's observation or action size differs from the env's, or when opening
    it could run code it holds and ``trust_checkpoint`` is False (see the module doc)."""
    if callable(policy):
        return policy
    if str(policy) == "zero":
        zero = np.zeros(env_act, dtype=np.float32)
        return lambda obs: zero
    path = Path(policy)
    if not path.is_file():
        raise CheckpointError(f"policy {str(policy)!r} is neither 'zero' nor a checkpoint file")
    if path.suffix == ".zip":
        return _load_sb3(path, env_obs, env_act, trust_checkpoint)
    if path.suffix == ".pt" and _is_torchscript(path):
        return _load_torchscript(path, env_obs, env_act, trust_checkpoint)
    if path.suffix == ".pt":
        return _load_rsl_rl(path, env_obs, env_act, trust_checkpoint)
    raise CheckpointError(f"unknown checkpoint type {path.suffix!r} ({path}): expected .zip or .pt")
