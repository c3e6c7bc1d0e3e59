"""Plan replay and video writing: play a plan in a `G1ConfinedTrack-*` env with zero
residual, render it and plot its tracking errors (``cwbp-gym replay``).

`write_video` is shared with `cwbp_gym.evaluate`. Rendering is offscreen (set
``MUJOCO_GL=egl`` or ``osmesa`` on machines without a display); MuJoCo, Gymnasium,
Matplotlib and imageio are imported when a function runs.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

__all__ = ["replay", "write_video"]

#: Curves of the tracking-error plot, in the order `replay` records them (units in labels).
_CURVES = ("base position [m]", "CoM [m]", "joint RMS [rad]", "hands/knees/feet mean [m]")


def write_video(frames: Iterable[np.ndarray], out: Path, fps: float) -> Path:
    """Write ``frames`` (H, W, 3) uint8 to ``out`` with imageio's ffmpeg plugin (MP4) at
    ``fps`` [1/s], one frame in memory at a time (a generator works); without
    ``imageio-ffmpeg`` installed, a GIF beside it at half the frame rate. Returns the file
    written."""
    import importlib.util
    import itertools

    import imageio.v2 as imageio

    Path(out).parent.mkdir(parents=True, exist_ok=True)
    if importlib.util.find_spec("imageio_ffmpeg") is not None:
        with imageio.get_writer(out, format="FFMPEG", fps=fps, macro_block_size=1) as writer:
            for frame in frames:
                writer.append_data(frame)
        return out
    gif = out.with_suffix(".gif")
    half = list(itertools.islice(frames, 0, None, 2))
    imageio.mimsave(gif, half, duration=2000.0 / fps, loop=0)
    return gif


def replay(
    env_id: str,
    *,
    plan: int | str = 0,
    dataset: str | None = None,
    out: Path,
    plot: Path | None = None,
    steps: int | None = None,
    width: int = 640,
    height: int = 480,
    label: str | None = None,
) -> tuple[Path, Path]:
    """Play plan ``plan`` (index in the env's plans, or job id) of ``dataset`` (name or path;
    None: the default) from its start with zero residual and no randomisation, for at most
    ``steps`` policy steps; write the video (``width`` x ``height`` [px]) to ``out`` and a
    tracking-error plot to ``plot`` (default ``OUT_tracking.png``). With ``label``, each
    frame is captioned with it and the simulated time. Returns (video, plot)."""
    import gymnasium as gym

    import cwbp_gym  # noqa: F401  (registers the ids)

    env = gym.make(env_id, dataset=dataset, dr=False, render_mode="rgb_array", width=width,
                   height=height).unwrapped  # fmt: skip
    obs, info = env.reset(seed=0, options={"plan": plan, "step": 0})
    s = env.observation_structure["critic"]
    rows, action, done, k = [], np.zeros(env.action_space.shape), False, 0
    frames = [_labelled(env.render(), label, 0.0)]
    while not done and (steps is None or k < steps):
        obs, _, term, trunc, info = env.step(action)
        c, k, done = obs["critic"], k + 1, term or trunc
        rows.append(
            (
                k * env.dt,
                np.linalg.norm(c[s["base_pos_error"]]),
                np.linalg.norm(c[s["com_error"]]),
                np.sqrt(np.mean(c[s["joint_pos_error"]] ** 2)),
                np.linalg.norm(c[s["ee_pos_error"]].reshape(-1, 3), axis=1).mean(),
            )
        )
        frames.append(_labelled(env.render(), label, k * env.dt))
    env.close()
    video = write_video(frames, out, fps=round(1.0 / env.dt))
    plot = plot or out.with_name(out.stem + "_tracking.png")
    fell = info.get("root_fall") or info.get("excessive_tilt") or info.get("torso_contact")
    end = "terminated" if fell else "end"
    _plot_tracking(np.array(rows), plot, f"{env_id} plan {info['plan']}: zero residual", end)
    return video, plot


def _labelled(img: np.ndarray, label: str | None, t: float) -> np.ndarray:
    """``img`` captioned with ``label`` and the simulated time ``t`` [s] (as is without)."""
    if label is None:
        return img
    from cwbp_gym.scenes.render import caption_image

    return caption_image(img, [label, f"t = {t:.2f} s"])


def _plot_tracking(rows: np.ndarray, path: Path, title: str, end: str) -> None:
    """Plot ``rows`` (n, 1 + 4): time [s] then the `_CURVES` errors, to the PNG ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, *curves = rows.T
    fig, ax = plt.subplots(figsize=(8, 4))
    for y, label in zip(curves, _CURVES, strict=True):
        ax.plot(t, y, label=label)
    ax.set(xlabel="time [s]", ylabel="tracking error", title=f"{title} ({end} at {t[-1]:.2f} s)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
