"""`make run`'s robot demo prints the summary and writes the PNG."""

from __future__ import annotations

import numpy as np
import pytest

from cwbp_gym import demo
from cwbp_gym.errors import CwbpError


def test_demo_writes_png_and_summary(tmp_path, capsys):
    out = tmp_path / "g1.png"
    assert demo.main(["--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "actuated=27" in text and "33.34114 kg" in text and "mj_step" in text
    if not out.exists():
        pytest.skip("no offscreen GL backend on this machine: " + text.splitlines()[-1])
    from PIL import Image

    image = np.asarray(Image.open(out))
    assert image.shape == (800, 1280, 3)
    assert image.std() > 10.0  # not a blank frame


def test_render_without_gl_raises_clear_error(monkeypatch):
    import mujoco

    def broken(*args, **kwargs):
        raise RuntimeError("no EGL display")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    model = demo.build_mujoco_model()
    with pytest.raises(CwbpError, match="offscreen rendering unavailable"):
        demo.render_views(model, mujoco.MjData(model))
