"""Closed-loop evaluation of a residual tracking policy on a `G1ConfinedTrack-*` env
(paper §V-D: traversal success under domain randomisation and pushes).

Each episode starts at step 0 of a plan (with spawn randomisation: the plan closest to a
random spawn, as in training; without: the plans in turn) and runs until the plan ends or
an episode termination. **Traversal success** of an episode: (1) it reaches the plan's
last step, in the plan's final contact phase, without any termination (root fall,
excessive tilt, torso contact, simulation instability), and (2) at that last step the base
position error is at most `SuccessCriterion.max_base_error` (0.15 m) and the mean error of the
hands, knees and feet (base-relative) at most `SuccessCriterion.max_frame_error`
(0.10 m). Tracking errors come from the noise-free critic observation: base position
[m], CoM [m], joint RMS [rad] and the mean of the six tracked frames [m], averaged over
each episode's steps, then over episodes.

>>> report = evaluate("G1ConfinedTrack-Hole-v0", "zero", episodes=10, dataset="dev.h5")
>>> report["traversal_rate"], report["falls"]

The report (also ``report.json`` in ``out_dir``): ``env_id``, ``policy``, ``episodes``,
``dr``, ``pushes``, ``dataset``, ``seed``, ``success_criterion``, ``traversal_rate``,
``successes``, ``falls`` (root fall, excessive tilt or torso contact), ``fall_rate``,
``ends`` (count per episode end: plan_end, root_fall, excessive_tilt, torso_contact,
sim_unstable), ``mean_tracking_error``
and ``final_tracking_error`` (keys `ERRORS`, units in ``error_units``), ``mean_return``,
``mean_episode_time`` [s], ``per_episode`` (the same per episode, with plan, sequence,
steps and end), ``videos`` (paths), ``wall_s`` and, with ``out_dir``, ``report_path``.

``policy``: ``"zero"`` (zero residual: pure plan replay under the PD), an SB3 ``.zip``, an
rsl-rl checkpoint ``.pt`` (or its TorchScript export), or a callable ``obs -> action``
on the flat policy observation. Videos are GIFs when ``imageio-ffmpeg`` is not installed.

**Checkpoints from others** are opened by `cwbp_gym.checkpoints`, which never runs code
a file holds unless ``trust_checkpoint`` (``--trust-checkpoint``) says so; its docstring
says which formats are safe to take from others.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cwbp_gym.checkpoints import CheckpointError, Policy, load_policy

__all__ = ["CheckpointError", "SuccessCriterion", "evaluate", "load_policy"]

ERRORS = ("base_position", "com", "joint_rms", "frames")  # units: m, m, rad, m


@dataclass(frozen=True, kw_only=True)
class SuccessCriterion:
    """Final tracking tolerances of a traversal (ours: the paper states none). The base
    tolerance covers the spawn offset (≤ 0.07 m) the robot keeps from its plan."""

    max_base_error: float = 0.15  # [m] base position error at the plan's last step
    max_frame_error: float = 0.10  # [m] mean hand/knee/foot error (base frame) there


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
           else "excessive_tilt" if info["excessive_tilt"]
           else "torso_contact" if info["torso_contact"] else "plan_end" if reached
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
    return sum(r["end"] in ("root_fall", "excessive_tilt", "torso_contact") for r in rows)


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
