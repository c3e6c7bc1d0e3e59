"""Closed-loop evaluation of a residual tracking policy on a `G1ConfinedTrack-*` env
(paper §V-D: traversal success under domain randomisation and pushes).

Each episode starts at step 0 of a plan (with spawn randomisation: the plan closest to a
random spawn, as in training; without: the plans in turn) and runs until the plan ends or
an episode termination. **Traversal success** of an episode: (1) it reaches the plan's
last step, in the plan's final contact phase, without any termination (root fall,
excessive tilt, simulation instability), and (2) at that last step the base position
error is at most `SuccessCriterion.max_base_error` (0.15 m) and the mean error of the
hands, knees and feet (base-relative) at most `SuccessCriterion.max_frame_error`
(0.10 m). Tracking errors come from the noise-free critic observation: base position
[m], CoM [m], joint RMS [rad] and the mean of the six tracked frames [m], averaged over
each episode's steps, then over episodes.

>>> report = evaluate("G1ConfinedTrack-Hole-v0", "zero", episodes=10, dataset="dev.h5")
>>> report["traversal_rate"], report["falls"]

The report (also ``report.json`` in ``out_dir``): ``env_id``, ``policy``, ``episodes``,
``dr``, ``pushes``, ``dataset``, ``seed``, ``success_criterion``, ``traversal_rate``,
``successes``, ``falls`` (root fall or excessive tilt), ``fall_rate``, ``ends`` (count per
episode end: plan_end, root_fall, excessive_tilt, sim_unstable), ``mean_tracking_error``
and ``final_tracking_error`` (keys `ERRORS`, units in ``error_units``), ``mean_return``,
``mean_episode_time`` [s], ``per_episode`` (the same per episode, with plan, sequence,
steps and end), ``videos`` (paths), ``wall_s`` and, with ``out_dir``, ``report_path``.

``policy``: ``"zero"`` (zero residual: pure plan replay under the PD), an SB3 ``.zip``, an
rsl-rl checkpoint ``.pt`` (or its TorchScript export), or a callable ``obs -> action``
on the flat policy observation. Videos are GIFs when ``imageio-ffmpeg`` is not installed.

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

import dataclasses
import io
import json
import os
import pickle
import re
import sys
import time
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cwbp_gym.errors import CwbpError

__all__ = ["CheckpointError", "SuccessCriterion", "evaluate", "load_policy"]

Policy = Callable[[np.ndarray], np.ndarray]  # (n_policy,) float32 -> (nu,) residual
ERRORS = ("base_position", "com", "joint_rms", "frames")  # units: m, m, rad, m


class CheckpointError(CwbpError):
    """A policy checkpoint is unreadable or does not fit the env (observation/action size)."""


@dataclass(frozen=True, kw_only=True)
class SuccessCriterion:
    """Final tracking tolerances of a traversal (ours: the paper states none). The base
    tolerance covers the spawn offset (≤ 0.07 m) the robot keeps from its plan."""

    max_base_error: float = 0.15  # [m] base position error at the plan's last step
    max_frame_error: float = 0.10  # [m] mean hand/knee/foot error (base frame) there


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


def _make_config(dr: bool, pushes: bool | None, config: Any) -> Any:
    from cwbp_gym.envs.config import BasePushConfig, HandPushConfig, make_config

    cfg = make_config(config, dr=dr)
    if pushes is None or pushes == dr:
        return cfg
    rand = dataclasses.replace(
        cfg.randomisation,
        base_push=BasePushConfig() if pushes else None,
        hand_push=HandPushConfig() if pushes else None,
    )
    return dataclasses.replace(cfg, randomisation=rand)


def _errors(c: np.ndarray, s: dict[str, slice]) -> np.ndarray:
    """(4,) tracking errors of one critic observation, in `ERRORS` order."""
    return np.array([
        float(np.linalg.norm(c[s["base_pos_error"]])),
        float(np.linalg.norm(c[s["com_error"]])),
        float(np.sqrt(np.mean(c[s["joint_pos_error"]] ** 2))),
        float(np.linalg.norm(c[s["ee_pos_error"]].reshape(-1, 3), axis=1).mean()),
    ])  # fmt: skip


def evaluate(
    env_id: str,
    policy: str | os.PathLike[str] | Policy = "zero",
    *,
    episodes: int = 10,
    dr: bool = True,
    pushes: bool | None = None,
    dataset: Any = None,
    sequence: str | None = None,
    config: Any = None,
    criterion: SuccessCriterion = SuccessCriterion(),  # frozen
    out_dir: str | os.PathLike[str] | None = None,
    videos: int = 0,
    video_size: tuple[int, int] = (400, 300),
    video_fps: float = 25.0,
    seed: int = 0,
    progress: bool = True,
    trust_checkpoint: bool = False,
) -> dict[str, Any]:
    """Run ``episodes`` episodes of ``policy`` and return the report (see the module doc).

    ``dr`` switches Table I randomisation, ``pushes`` the base and hand pushes (None:
    as ``dr``). With ``out_dir``, ``report.json`` and the first ``videos`` episodes'
    videos (``episode_000.gif``, or .mp4 with imageio-ffmpeg; ``video_size`` [px],
    ``video_fps`` frames per simulated second) are written there. ``trust_checkpoint``
    lets a checkpoint that may run code load anyway (module doc: checkpoints from others)."""
    import gymnasium as gym
    from tqdm import tqdm

    import cwbp_gym  # noqa: F401  (registers the ids)
    from cwbp_gym.replay import write_video

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if videos and out_dir is None:
        raise ValueError("videos need an out_dir to be written to")
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    cfg = _make_config(dr, pushes, config)
    kw = {"render_mode": "rgb_array", "width": video_size[0], "height": video_size[1]}
    env = gym.make(env_id, dataset=dataset, sequence=sequence, config=cfg,
                   **(kw if videos else {}))  # fmt: skip
    base = env.unwrapped
    stride = max(1, round(1.0 / (video_fps * base.dt)))  # policy steps per video frame
    fps = max(1, round(1.0 / (stride * base.dt)))
    rows, video_files, t0 = [], [], time.perf_counter()
    try:
        n_obs, n_act = env.observation_space["policy"].shape[0], env.action_space.shape[0]
        act = load_policy(policy, n_obs, n_act, trust_checkpoint=trust_checkpoint)
        bar = tqdm(range(episodes), desc=f"evaluate {env_id}", unit="ep", disable=not progress)
        for i in bar:
            record = out is not None and i < videos
            options = {"step": 0} if cfg.randomisation.spawn else {"plan": i % len(base.plans)}
            row, frames = _episode(env, act, seed + i, options, criterion, stride if record else 0)
            rows.append({"episode": i, **row})
            if record:
                video = write_video(frames, out / f"episode_{i:03d}.mp4", fps=fps)
                video_files.append(str(video))
            bar.set_postfix(success=sum(r["success"] for r in rows), falls=_falls(rows))
    finally:
        env.close()
    report = _report(env_id, policy, rows, dr=dr, pushes=dr if pushes is None else pushes,
                     dataset=base.dataset.source, criterion=criterion, seed=seed)  # fmt: skip
    report.update(videos=video_files, wall_s=time.perf_counter() - t0)
    if out is not None:
        report["report_path"] = str(out / "report.json")
        (out / "report.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    return report


def _episode(
    env: Any,
    act: Policy,
    seed: int,
    options: dict[str, int],
    criterion: SuccessCriterion,
    stride: int,
) -> tuple[dict[str, Any], list[np.ndarray]]:
    """One episode from step 0 of a plan: its report row and, with ``stride`` > 0, every
    ``stride``-th rendered frame."""
    base = env.unwrapped
    s = base.observation_structure["critic"]
    obs, info = env.reset(seed=seed, options={**options, "step": 0})
    ref = base.reference(info["plan_index"])
    frames = [env.render()] if stride else []
    errs, ret, term = [], 0.0, False
    while True:
        obs, r, term, trunc, info = env.step(np.asarray(act(obs["policy"]), dtype=np.float32))
        ret += r
        errs.append(_errors(obs["critic"], s))
        if stride and info["step"] % stride == 0:
            frames.append(env.render())
        if term or trunc:
            break
    errs_a, plan = np.array(errs), base.plans[info["plan_index"]]
    reached = not term and info["step"] == ref.n_steps and info["phase"] == int(ref.phase[-1])
    ok = reached and errs_a[-1, 0] <= criterion.max_base_error
    ok = bool(ok and errs_a[-1, 3] <= criterion.max_frame_error)
    end = ("sim_unstable" if info["sim_unstable"] else "root_fall" if info["root_fall"]
           else "excessive_tilt" if info["excessive_tilt"] else "plan_end" if reached
           else "truncated")  # fmt: skip
    row = {
        "plan": info["plan"], "plan_index": info["plan_index"], "sequence": plan.sequence,
        "knee_style": plan.knee_style, "success": ok, "end": end, "steps": info["step"],
        "time": info["time"], "plan_duration": ref.n_steps * base.dt, "return": ret,
        "mean_error": dict(zip(ERRORS, errs_a.mean(0).tolist(), strict=True)),
        "final_error": dict(zip(ERRORS, errs_a[-1].tolist(), strict=True)),
    }  # fmt: skip
    return row, frames


def _falls(rows: list[dict[str, Any]]) -> int:
    return sum(r["end"] in ("root_fall", "excessive_tilt") for r in rows)


def _mean(rows: list[dict[str, Any]], group: str, key: str) -> float:
    return float(np.mean([r[group][key] for r in rows]))


def _report(env_id: str, policy: Any, rows: list[dict], **settings: Any) -> dict[str, Any]:
    n, ends = len(rows), [r["end"] for r in rows]
    crit = settings.pop("criterion")
    name = "zero" if str(policy) == "zero" else getattr(policy, "__name__", str(policy))
    return {
        "env_id": env_id, "policy": name, "episodes": n, **settings,
        "success_criterion": dataclasses.asdict(crit),
        "traversal_rate": sum(r["success"] for r in rows) / n,
        "successes": sum(r["success"] for r in rows),
        "falls": _falls(rows), "fall_rate": _falls(rows) / n,
        "ends": {e: ends.count(e) for e in sorted(set(ends))},
        "mean_tracking_error": {k: _mean(rows, "mean_error", k) for k in ERRORS},
        "final_tracking_error": {k: _mean(rows, "final_error", k) for k in ERRORS},
        "error_units": {"base_position": "m", "com": "m", "joint_rms": "rad", "frames": "m"},
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "mean_episode_time": float(np.mean([r["time"] for r in rows])),
        "per_episode": rows,
    }  # fmt: skip
