"""``cwbp-gym list`` and ``cwbp-gym replay``: the env suite's subcommands.

`register` adds both to a ``cwbp-gym`` subparsers object; heavy imports happen when a
subcommand runs. ``python -m cwbp_gym.cli_envs replay ...`` works without ``cli.py``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cwbp_gym.errors import CwbpError

__all__ = ["register", "replay", "write_video"]


def _run_list(args: argparse.Namespace) -> int:
    from cwbp_gym.dataset.registry import resolve
    from cwbp_gym.envs.registration import DEFAULT_DATASET, ENV_IDS
    from cwbp_gym.registry import list_sequences

    try:
        where = str(resolve(DEFAULT_DATASET)[0])
    except CwbpError:
        where = "not available: pass dataset=PATH (see cwbp-planner build-dataset)"
    print(f"default dataset {DEFAULT_DATASET}: {where}")
    for env_id, testbed in ENV_IDS.items():
        print(f"{env_id:36s} testbed {testbed:15s} sequences {', '.join(list_sequences(testbed))}")
    return 0


def write_video(frames: list, out: Path, fps: int) -> Path:
    """Write ``frames`` (H, W, 3) uint8 to ``out`` with imageio's ffmpeg plugin (MP4);
    without ``imageio-ffmpeg`` installed, a GIF beside it at half the frame rate. Returns
    the file written."""
    import importlib.util

    import imageio.v2 as imageio

    if importlib.util.find_spec("imageio_ffmpeg") is not None:
        with imageio.get_writer(out, format="FFMPEG", fps=fps, macro_block_size=1) as writer:
            for frame in frames:
                writer.append_data(frame)
        return out
    gif = out.with_suffix(".gif")
    imageio.mimsave(gif, frames[::2], duration=2000.0 / fps, loop=0)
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
) -> tuple[Path, Path]:
    """Play plan ``plan`` from its start with zero residual and no randomisation; write the
    video and a tracking-error plot. Returns (video, plot) paths."""
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    import cwbp_gym  # noqa: F401  (registers the ids)

    env = gym.make(env_id, dataset=dataset, dr=False, render_mode="rgb_array", width=width,
                   height=height).unwrapped  # fmt: skip
    obs, info = env.reset(seed=0, options={"plan": plan, "step": 0})
    s = env.observation_structure["critic"]
    rows, frames, action = [], [env.render()], np.zeros(env.action_space.shape)
    done, k = False, 0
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
        frames.append(env.render())
    env.close()
    video = write_video(frames, out, fps=round(1.0 / env.dt))
    plot = plot or out.with_name(out.stem + "_tracking.png")
    t, *curves = np.array(rows).T
    fig, ax = plt.subplots(figsize=(8, 4))
    for y, label in zip(
        curves,
        ("base position [m]", "CoM [m]", "joint RMS [rad]", "hands/knees/feet mean [m]"),
        strict=True,
    ):
        ax.plot(t, y, label=label)
    end = "terminated" if info.get("root_fall") or info.get("excessive_tilt") else "end"
    ax.set(
        xlabel="time [s]",
        ylabel="tracking error",
        title=f"{env_id} plan {info['plan']}: zero residual ({end} at {t[-1]:.2f} s)",
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(plot, dpi=100)
    plt.close(fig)
    return video, plot


def _run_replay(args: argparse.Namespace) -> int:
    plan = int(args.plan) if args.plan.isdigit() else args.plan
    video, plot = replay(
        args.env,
        plan=plan,
        dataset=args.dataset,
        out=args.out,
        plot=args.plot,
        steps=args.steps,
        width=args.width,
        height=args.height,
    )
    if video.suffix != args.out.suffix:
        print(
            f"no ffmpeg for imageio (pip install imageio-ffmpeg): wrote a GIF instead of "
            f"{args.out.name}"
        )
    print(f"video: {video}\ntracking-error plot: {plot}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``list`` and ``replay`` to the ``cwbp-gym`` subcommands."""
    p = sub.add_parser(
        "list",
        help="list the G1ConfinedTrack env ids, testbeds and sequences",
        description="The registered env ids, their testbed and contact "
        "sequences, and where the default dataset is.",
    )
    p.set_defaults(func=_run_list)
    p = sub.add_parser(
        "replay",
        help="play a plan in an env with zero residual: video and tracking plot",
        description="Reset the env at the start of plan K (no domain randomisation), step "
        "with a zero residual until the plan ends or the robot falls, render the tracking "
        "camera to a video (MP4; a GIF when imageio has no ffmpeg) and plot the tracking "
        "errors. With the G1's tracking PD gains alone the robot does not stay up for long: "
        "the residual policy is what balances it.",
    )
    p.add_argument("--env", required=True, help="env id, e.g. G1ConfinedTrack-Hole-v0")
    p.add_argument("--plan", default="0", help="plan index in the env's plans, or a job id")
    p.add_argument("--dataset", default=None, help="dataset path or name (default: shipped)")
    p.add_argument("--out", type=Path, default=Path("plan.mp4"), help="video file (plan.mp4)")
    p.add_argument(
        "--plot", type=Path, default=None, help="tracking-error PNG (default: OUT_tracking.png)"
    )
    p.add_argument("--steps", type=int, default=None, help="stop after this many steps")
    p.add_argument("--width", type=int, default=640, help="frame width [px] (640)")
    p.add_argument("--height", type=int, default=480, help="frame height [px] (480)")
    p.set_defaults(func=_run_replay)
