"""The robot demo: render the standing G1 with its collision primitives and print the
model summary (DoF, mass, planning frames, limits, physics step cost).

``python -m cwbp_gym.demo --out out/g1_standing.png``
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import mujoco
import numpy as np

from cwbp_gym.errors import CwbpError
from cwbp_gym.robot import g1
from cwbp_gym.robot.collision_model import PROXY_SET, REFINED_SET
from cwbp_gym.robot.mujoco_model import (
    COLLISION_GROUP,
    VISUAL_GROUP,
    build_mujoco_model,
    standing_qpos,
)


def render_views(
    model: mujoco.MjModel, data: mujoco.MjData, *, width: int = 640, height: int = 800
) -> np.ndarray:
    """Front and side views (height, 2 * width, 3) uint8 with collision primitives shown."""
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # no GL backend: EGL / OSMesa missing
        raise CwbpError(
            f"offscreen rendering unavailable with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
            f"({type(exc).__name__}: {exc}); try MUJOCO_GL=egl or MUJOCO_GL=osmesa"
        ) from exc
    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    option.geomgroup[0] = option.geomgroup[VISUAL_GROUP] = option.geomgroup[COLLISION_GROUP] = 1
    option.sitegroup[:] = 0
    option.sitegroup[4] = 1
    views = []
    for azimuth in (180.0, 90.0):
        cam = mujoco.MjvCamera()
        cam.lookat[:] = [data.qpos[0], data.qpos[1], 0.62]
        cam.distance, cam.azimuth, cam.elevation = 2.4, azimuth, -8.0
        renderer.update_scene(data, camera=cam, scene_option=option)
        views.append(renderer.render())
    renderer.close()
    return np.concatenate(views, axis=1)


def summary(model: mujoco.MjModel) -> str:
    """A human-readable table of the model."""
    specs = g1.joint_specs()
    lines = [
        f"Unitree G1 ({g1.urdf_path().name}), model hash {g1.model_hash()[:12]}",
        f"  DoF: nq={model.nq} nv={model.nv} actuated={model.nu} "
        f"(locked: {', '.join(g1.DEFAULT_LOCKED_JOINTS)})",
        f"  mass: {model.body_subtreemass[0]:.5f} kg",
        f"  collision primitives: {len(REFINED_SET.primitives)} refined "
        f"({len(REFINED_SET.self_pairs)} self pairs), {len(PROXY_SET.primitives)} Stage-2 "
        f"proxies ({len(PROXY_SET.self_pairs)} pairs)",
        "  planning frames: "
        + ", ".join(f"{f.name}<-{f.link}" for f in g1.PLANNING_FRAMES.values()),
        f"  {'joint':28s} {'lower':>8s} {'upper':>8s} {'effort':>7s} {'vel':>5s} "
        f"{'kp':>7s} {'kd':>6s} motor",
    ]
    for name in g1.actuated_joints():
        s = specs[name]
        kp, kd = s.gains("tracking")
        lines.append(
            f"  {name:28s} {s.lower:8.3f} {s.upper:8.3f} {s.effort:7.1f} "
            f"{s.velocity:5.0f} {kp:7.2f} {kd:6.3f} {s.motor}"
        )
    return "\n".join(lines)


def step_cost_us(model: mujoco.MjModel, steps: int = 2000) -> float:
    """Mean wall time of `mujoco.mj_step` [µs] of the standing robot on flat ground."""
    data = mujoco.MjData(model)
    data.qpos[:] = standing_qpos(model)
    data.ctrl[:] = g1.standing_joint_positions()
    for _ in range(100):
        mujoco.mj_step(model, data)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t0) / steps * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("out/g1_standing.png"),
        help="PNG to write (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    model = build_mujoco_model()
    print(summary(model))
    print(
        f"  mj_step (standing, flat ground, dt={model.opt.timestep * 1e3:.1f} ms): "
        f"{step_cost_us(model):.1f} µs"
    )
    data = mujoco.MjData(model)
    data.qpos[:] = standing_qpos(model)
    mujoco.mj_forward(model, data)
    try:
        image = render_views(model, data)
    except CwbpError as exc:
        print(f"render skipped: {exc}")
        return 0
    from PIL import Image

    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(args.out)
    print(f"wrote {args.out} (front and side views, collision primitives in orange)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
