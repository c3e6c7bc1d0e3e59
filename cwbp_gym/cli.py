"""``cwbp-gym``: the gym package's command line (``python -m cwbp_gym.cli`` works too).

Subcommands are declared with `cwbp_gym.clikit` and only parse arguments and call the
library: `cwbp_gym.scenes`, `cwbp_gym.replay`, `cwbp_gym.evaluate`. Heavy imports happen
when a subcommand runs.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from cwbp_gym.clikit import CommandLine
from cwbp_gym.errors import CwbpError

__all__ = ["CLI", "build_parser", "main"]

CLI = CommandLine(
    "cwbp-gym", "Confined-space G1 testbeds, reference-plan datasets and tracking envs."
)


@CLI.command(
    "testbeds",
    help="list the testbeds, their confinement ratio C_r and their contact sequences",
    description="Table of the registry's testbeds: C_r = E_ca / A_ca computed from the "
    "geometry and the robot model (cwbp_gym.confinement), the testbed's reference value "
    "where it gives one (the paper's, for the shipped three), and the contact sequences "
    "defined on each; then every file that does not load, with its error, and every "
    "warning (e.g. an obstacle floating free of support).",
)
def _testbeds(args: argparse.Namespace) -> int:
    from cwbp_gym.confinement import confinement
    from cwbp_gym.registry import check_registry

    check = check_registry()
    rows = [("testbed", "C_r", "reference", "E_ca [m^2]", "A_ca [m^2]", "sequences")]
    for name in sorted([*check.testbeds, *check.broken_names("testbed")]):
        if name not in check.testbeds:
            rows.append((name, "-", "-", "-", "-", "broken (see below)"))
            continue
        c = confinement(check.testbeds[name])
        ref = "-" if c.paper_value is None else f"{c.paper_value:.2f}".removesuffix("0")
        seqs = [
            f"{s} ({check.sequences[s].duration:g} s, {len(check.sequences[s].phases)} phases)"
            for s in check.sequences_of(name)
        ]
        rows.append(
            (name, f"{c.ratio:.2f}", ref, f"{c.e_ca:.3f}", f"{c.a_ca:.3f}", ", ".join(seqs) or "-")
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for r in rows:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=False)) + "  " + r[-1])
    for line in check.report():
        print(line)
    return 0


def _render_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", help="testbed name (see `cwbp-gym testbeds`)")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--sequence", default=None, help="contact sequence to draw (of this testbed)")
    p.add_argument("--width", type=int, default=960, help="image width [px] (default 960)")
    p.add_argument("--height", type=int, default=720, help="image height [px] (default 720)")


@CLI.command(
    "render-testbed",
    help="render a testbed with the G1 at its nominal start to a PNG",
    description="Offscreen MuJoCo picture of a testbed (set MUJOCO_GL=egl or osmesa on "
    "machines without a display). With --sequence, each phase's contact targets and "
    "goals are drawn as ghost markers.",
    arguments=_render_arguments,
)
def _render_testbed(args: argparse.Namespace) -> int:
    from cwbp_gym.scenes import render_testbed

    path = render_testbed(
        args.name, args.out, sequence=args.sequence, width=args.width, height=args.height
    )
    print(path)
    return 0


@CLI.command(
    "list",
    help="list the G1ConfinedTrack env ids, testbeds and sequences",
    description="The registered env ids (G1ConfinedTrack-<Testbed>-v0 for every testbed of "
    "the registry, $CWBP_REGISTRY included, and G1ConfinedTrack-v0 with testbed=NAME), "
    "their testbed and contact sequences, where the default dataset is, and the registry "
    "files that do not load.",
)
def _list(args: argparse.Namespace) -> int:
    from cwbp_gym.dataset import resolve_dataset
    from cwbp_gym.envs.registration import DEFAULT_DATASET, TESTBED_ARG_ID, registry_env_ids
    from cwbp_gym.registry import check_registry

    try:
        where = str(resolve_dataset(DEFAULT_DATASET).path)
    except CwbpError:
        where = "not available: pass dataset=PATH (see cwbp-planner build-dataset)"
    print(f"default dataset {DEFAULT_DATASET}: {where}")
    check = check_registry()
    for env_id, testbed in registry_env_ids().items():
        if testbed in check.testbeds:
            what = f"sequences {', '.join(check.sequences_of(testbed)) or '-'}"
        else:
            broken = testbed in check.broken_names("testbed")
            what = "broken (see below)" if broken else "not in the registry"
        print(f"{env_id:36s} testbed {testbed:15s} {what}")
    print(f"{TESTBED_ARG_ID:36s} testbed=NAME, any of {sorted(check.testbeds)}")
    for line in check.report():
        print(line)
    return 0


def _replay_arguments(p: argparse.ArgumentParser) -> None:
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


@CLI.command(
    "replay",
    help="play a plan in an env with zero residual: video and tracking plot",
    description="Reset the env at the start of plan K (no domain randomisation), step "
    "with a zero residual until the plan ends or the robot falls, render the tracking "
    "camera to a video (MP4; a GIF when imageio has no ffmpeg) and plot the tracking "
    "errors. With the G1's tracking PD gains alone the robot does not stay up for long: "
    "the residual policy is what balances it.",
    arguments=_replay_arguments,
)
def _replay(args: argparse.Namespace) -> int:
    from cwbp_gym.replay import replay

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


def _render_plan_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--dataset", default=None, help="dataset path or registry name (default: the shipped one)"
    )
    p.add_argument(
        "--plan",
        default="0",
        help="plan index among all the file's plans (feasible or not), or job id",
    )
    p.add_argument("--out", type=Path, default=Path("plan.mp4"), help="video file (plan.mp4)")
    p.add_argument(
        "--poster", type=Path, default=None, help="poster PNG, a panel per contact phase "
        "(default: OUT with .png)"
    )  # fmt: skip
    p.add_argument("--no-video", action="store_true", help="write the poster only")
    p.add_argument("--fps", type=float, default=30.0, help="video frames per second (30)")
    p.add_argument("--width", type=int, default=640, help="frame width per view [px] (640)")
    p.add_argument("--height", type=int, default=480, help="frame height [px] (480)")
    p.add_argument("--side", action="store_true", help="add a side view, right of the tracking one")
    p.add_argument("--ghost", action="store_true", help="overlay the Stage 1-2 frame guides")


@CLI.command(
    "render-plan",
    help="video and poster of a plan's planned motion: contacts, forces, phases",
    description="Play plan K of a dataset kinematically at real time (the state set from the "
    "plan at each frame, no physics) in its testbed scene from the tracking camera: active "
    "contacts as spheres, planned contact forces as arrows (0.5 m per body weight), phase and "
    "time in a caption; infeasible plans are rendered too, labelled so. Also writes a poster "
    "PNG, one panel per contact phase. See cwbp_gym.plan_video.",
    arguments=_render_plan_arguments,
)
def _render_plan(args: argparse.Namespace) -> int:
    from cwbp_gym.envs.registration import DEFAULT_DATASET
    from cwbp_gym.plan_video import render_plan, verdict

    r = render_plan(
        args.dataset or DEFAULT_DATASET, args.plan, out=None if args.no_video else args.out,
        poster=args.poster or args.out.with_suffix(".png"), fps=args.fps, width=args.width,
        height=args.height, side=args.side, ghost=args.ghost,
    )  # fmt: skip
    p = r.plan
    print(f"plan {p.job_id}: {p.testbed} / {p.sequence}, {p.plan_kind}, {verdict(p)}")
    if r.video is not None:
        print(f"video: {r.video} ({r.frames} frames at {r.fps:g} fps, kinematic)")
    print(f"poster: {r.poster}\nrendered in {r.seconds:.1f} s")
    return 0


def _on_off(value: str) -> bool:
    if value not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected 'on' or 'off', got {value!r}")
    return value == "on"


def _evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", required=True, help="env id, e.g. G1ConfinedTrack-Hole-v0")
    p.add_argument(
        "--policy", default="zero", help="'zero' (plan replay under PD), an SB3 .zip or rsl-rl .pt"
    )
    p.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="also load a --policy file that can run code when opened (TorchScript, a .pt "
        "holding pickled objects, an SB3 .zip's pickled settings): only files whose author "
        "you trust; rsl-rl runner checkpoints and SB3 MlpPolicy files load as data without it",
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


@CLI.command(
    "evaluate",
    help="traversal success, tracking errors and falls of a policy (or zero residual)",
    description="Run a residual policy from step 0 of the env's plans and report the "
    "traversal success rate (the plan's last step reached in its final phase with no "
    "termination, final base error <= 0.15 m and mean hand/knee/foot error <= 0.10 m), "
    "mean tracking errors, falls, a JSON report and optional videos (GIF without "
    "imageio-ffmpeg). See cwbp_gym.evaluate.",
    arguments=_evaluate_arguments,
)
def _evaluate(args: argparse.Namespace) -> int:
    from cwbp_gym.evaluate import evaluate

    report = evaluate(
        args.env, args.policy, episodes=args.episodes, dr=args.dr, pushes=args.pushes,
        dataset=args.dataset, sequence=args.sequence, out_dir=args.out, videos=args.videos,
        seed=args.seed, progress=not args.quiet, trust_checkpoint=args.trust_checkpoint,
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


def build_parser() -> argparse.ArgumentParser:
    """The ``cwbp-gym`` argument parser."""
    return CLI.build_parser()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``cwbp-gym``; returns the exit code (2 on a `CwbpError`)."""
    return CLI.main(argv)


if __name__ == "__main__":
    sys.exit(main())
