"""Pictures and the ``cwbp-gym`` subcommands of the registry."""

from __future__ import annotations

import numpy as np
import pytest

from cwbp_gym import cli
from cwbp_gym.errors import CwbpError
from cwbp_gym.scenes import render_testbed


def _render_or_skip(*args, **kwargs):
    try:
        return render_testbed(*args, **kwargs)
    except CwbpError as exc:
        if "cannot render offscreen" in str(exc):
            pytest.skip(f"no offscreen GL backend here: {exc}")
        raise


def test_render_with_sequence_markers(tmp_path):
    from PIL import Image

    plain = _render_or_skip("Hole", tmp_path / "plain.png", width=320, height=240, caption=False)
    marked = _render_or_skip(
        "Hole", tmp_path / "marked.png", sequence="hole_step_over", width=320, height=240,
        caption=False,
    )  # fmt: skip
    a = np.asarray(Image.open(plain).convert("RGB"), dtype=float)
    b = np.asarray(Image.open(marked).convert("RGB"), dtype=float)
    assert a.shape == b.shape == (240, 320, 3)
    assert a.std() > 10.0  # not a blank frame
    assert np.abs(a - b).mean() > 0.5  # the markers (and see-through walls) show


def test_render_refuses_a_foreign_sequence(tmp_path):
    with pytest.raises(CwbpError, match="belongs to testbed 'TiltedStairs', not 'Hole'"):
        render_testbed("Hole", tmp_path / "x.png", sequence="tilted_stairs_opposing_hand_foot")


def test_render_without_gl_raises_a_clear_error(monkeypatch, tmp_path):
    import mujoco

    def broken(*args, **kwargs):
        raise RuntimeError("no EGL display")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    with pytest.raises(CwbpError, match=r"cannot render offscreen.*MUJOCO_GL=osmesa"):
        render_testbed("Hole", tmp_path / "x.png")


def test_cli_testbeds_table(capsys):
    assert cli.main(["testbeds"]) == 0
    out = capsys.readouterr().out
    for name, paper in (("Hole", "1.4"), ("ObstructedHole", "1.5"), ("TiltedStairs", "2.0")):
        row = next(line for line in out.splitlines() if line.startswith(name + " "))
        ratio = float(row.split()[1])
        assert abs(ratio - float(paper)) <= 0.15 and f" {paper} " in row
    assert "hole_step_over (12 s, 4 phases)" in out
    assert "tilted_stairs_opposing_hand_foot (18 s, 6 phases)" in out


def test_cli_render_testbed(tmp_path, capsys):
    out = tmp_path / "stairs.png"
    try:
        args = ["render-testbed", "TiltedStairs", "--out", str(out), "--width", "200"]
        args += ["--height", "150", "--sequence", "tilted_stairs_opposing_hand_foot"]
        code = cli.main(args)
    finally:
        err = capsys.readouterr().err
    if code == 2 and "cannot render offscreen" in err:
        pytest.skip("no offscreen GL backend here")
    assert code == 0 and out.is_file()


def test_cli_errors_are_one_line(capsys):
    assert cli.main(["render-testbed", "Hatch", "--out", "x.png"]) == 2
    err = capsys.readouterr().err
    assert "unknown testbed 'Hatch'; valid: ['Hole', 'ObstructedHole', 'TiltedStairs']" in err
    with pytest.raises(SystemExit):
        cli.main(["--help"])
