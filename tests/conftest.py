"""Process settings that must precede the first import of the libraries they steer:

* cwbp_gym sets ``MUJOCO_GL=egl`` (unless set), and MuJoCo fixes its OpenGL backend when
  it is first imported;
* one OpenMP thread for Eigen (``OMP_NUM_THREADS``, as `cwbp_planner` sets for itself),
  read when libgomp loads: test modules import pinocchio before cwbp_planner, and Eigen's
  spin-waiting threads made a flat-ground Stage-3 iteration ~30x slower on a loaded
  2-core machine (60 s against 2 s).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cwbp_gym  # noqa: F401
