"""``cwbp-gym list`` and ``cwbp-gym replay`` (video and tracking-error plot)."""

from __future__ import annotations

import pytest

from cwbp_gym import cli
from cwbp_gym.envs.registration import DEFAULT_DATASET


def test_list(capsys) -> None:
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    assert "G1ConfinedTrack-ObstructedHole-v0" in out and DEFAULT_DATASET in out


def test_subcommands_are_declared() -> None:
    names = [c.name for c in cli.CLI.commands]
    assert names == ["testbeds", "render-testbed", "list", "replay", "render-plan", "evaluate"]
    args = cli.build_parser().parse_args(["replay", "--env", "G1ConfinedTrack-Hole-v0",
                                          "--plan", "2"])  # fmt: skip
    assert args.command == "replay" and args.plan == "2"


def test_replay_writes_video_and_plot(dev_dataset, tmp_path, capsys) -> None:
    out = tmp_path / "plan.mp4"
    try:
        code = cli.main(["replay", "--env", "G1ConfinedTrack-TiltedStairs-v0", "--plan",
                              "1", "--dataset", str(dev_dataset), "--out", str(out), "--steps",
                              "4", "--width", "160", "--height", "120"])  # fmt: skip
    except Exception as exc:  # no OpenGL backend on this machine
        if "gl" in str(exc).lower() or "render" in str(exc).lower():
            pytest.skip(f"offscreen rendering unavailable: {exc}")
        raise
    assert code == 0
    video = out if out.exists() else out.with_suffix(".gif")
    assert video.stat().st_size > 0 and (tmp_path / "plan_tracking.png").stat().st_size > 0
    assert str(video) in capsys.readouterr().out
