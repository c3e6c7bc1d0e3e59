"""``cwbp-gym evaluate``: the command line of `cwbp_gym.evaluate.evaluate`."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register"]


def _on_off(value: str) -> bool:
    if value not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected 'on' or 'off', got {value!r}")
    return value == "on"


def _run(args: argparse.Namespace) -> int:
    from cwbp_gym.evaluate import evaluate

    report = evaluate(
        args.env, args.policy, episodes=args.episodes, dr=args.dr, pushes=args.pushes,
        dataset=args.dataset, sequence=args.sequence, out_dir=args.out, videos=args.videos,
        seed=args.seed, progress=not args.quiet,
    )  # fmt: skip
    e = report["mean_tracking_error"]
    print(
        f"{args.env} policy {report['policy']}: traversal {report['successes']}/"
        f"{report['episodes']} ({100 * report['traversal_rate']:.0f} %), falls {report['falls']}, "
        f"ends {report['ends']}\nmean tracking error: base {e['base_position']:.3f} m, CoM "
        f"{e['com']:.3f} m, joints {e['joint_rms']:.3f} rad (RMS), frames {e['frames']:.3f} m"
    )
    if any(v.endswith(".gif") for v in report["videos"]):
        print("videos written as GIF (no imageio-ffmpeg; pip install imageio-ffmpeg for MP4)")
    for v in report["videos"]:
        print(f"video: {v}")
    if "report_path" in report:
        print(f"report: {report['report_path']}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``evaluate`` to the ``cwbp-gym`` subcommands."""
    p = sub.add_parser(
        "evaluate",
        help="traversal success, tracking errors and falls of a policy (or zero residual)",
        description="Run a residual policy from step 0 of the env's plans and report the "
        "traversal success rate (the plan's last step reached in its final phase with no "
        "termination, final base error <= 0.15 m and mean hand/knee/foot error <= 0.10 m), "
        "mean tracking errors, falls, a JSON report and optional videos (GIF without "
        "imageio-ffmpeg). See cwbp_gym.evaluate.",
    )
    p.add_argument("--env", required=True, help="env id, e.g. G1ConfinedTrack-Hole-v0")
    p.add_argument(
        "--policy", default="zero", help="'zero' (plan replay under PD), an SB3 .zip or rsl-rl .pt"
    )
    p.add_argument("--episodes", type=int, default=10, help="episodes to run (10)")
    p.add_argument("--dr", type=_on_off, default=True, help="Table I randomisation: on|off (on)")
    p.add_argument(
        "--pushes", type=_on_off, default=None, help="base and hand pushes: on|off (as --dr)"
    )
    p.add_argument("--dataset", default=None, help="dataset path or name (default: shipped)")
    p.add_argument("--sequence", default=None, help="only the plans of this contact sequence")
    p.add_argument("--out", type=Path, default=None, help="folder for report.json and videos")
    p.add_argument("--videos", type=int, default=0, help="record the first N episodes (0)")
    p.add_argument("--seed", type=int, default=0, help="episode i is reset with seed+i (0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)
