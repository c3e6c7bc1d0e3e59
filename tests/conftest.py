"""Import cwbp_gym before any test module imports mujoco: cwbp_gym sets ``MUJOCO_GL=egl``
(unless set), and MuJoCo fixes its OpenGL backend when it is first imported."""

from __future__ import annotations

import cwbp_gym  # noqa: F401
