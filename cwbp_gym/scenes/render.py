"""Pictures of a testbed: the G1 standing at its nominal start and, optionally, a contact
sequence drawn as ghost markers (MuJoCo offscreen renderer; ``MUJOCO_GL`` picks the
backend: ``egl`` on GPUs and Mesa, ``osmesa`` with Debian's ``libosmesa6``).

Markers: a sphere per contact target (feet yellow, palms red) and per goal (smaller;
knees blue, torso green), with a short arrow along each contact's surface normal and a
thin line joining each frame's successive targets; later phases are drawn more opaque.
The marker, caption and offscreen-renderer helpers are shared with `cwbp_gym.plan_video`.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from cwbp_gym.errors import CwbpError
from cwbp_gym.registry import Sequence, Testbed, load_sequence, load_testbed
from cwbp_gym.robot import g1
from cwbp_gym.scenes.builder import build_scene_model, env_geom_ids, nominal_qpos

_COLOURS = {
    "foot": (0.95, 0.8, 0.1),
    "palm": (0.9, 0.15, 0.15),
    "knee": (0.2, 0.45, 0.95),
    "torso": (0.2, 0.8, 0.3),
}


def frame_colour(frame: str, alpha: float) -> np.ndarray:
    """RGBA (4,) float32 of a planning frame's kind (feet yellow, palms red, knees blue,
    torso green) with opacity ``alpha``."""
    kind = next(k for k in _COLOURS if k in frame)
    return np.array([*_COLOURS[kind], alpha], dtype=np.float32)


def add_marker(scene: mujoco.MjvScene, kind: int, size, pos, rgba) -> None:
    """Append a user geom of type ``kind`` (``mjtGeom``), ``size`` (3,) [m] at ``pos`` (3,)
    [m] to ``scene``; silently dropped once the scene is full."""
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom], kind, np.asarray(size, float), np.asarray(pos, float),
        np.eye(3).ravel(), rgba,
    )  # fmt: skip
    scene.geoms[scene.ngeom].emission = 0.5
    scene.ngeom += 1


def add_connector(scene: mujoco.MjvScene, kind: int, width: float, a, b, rgba) -> None:
    """Append a connector geom (``kind``: capsule, cylinder, line or arrow) of ``width`` [m]
    from ``a`` to ``b`` (3,) [m] to ``scene`` (MuJoCo draws arrows to half way: see
    `add_arrow`); dropped when the scene is full or the segment is shorter than 1 µm."""
    if scene.ngeom >= scene.maxgeom or np.linalg.norm(np.subtract(b, a)) < 1e-6:
        return
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
    mujoco.mjv_connector(geom, kind, width, np.asarray(a, float), np.asarray(b, float))
    geom.emission = 0.5
    scene.ngeom += 1


def add_arrow(scene: mujoco.MjvScene, width: float, tail, tip, rgba) -> None:
    """Append an arrow of shaft ``width`` [m] from ``tail`` to ``tip`` (3,) [m] to ``scene``.
    MuJoCo draws an ``mjGEOM_ARROW`` of length L over [0, L/2] (shaft to L/3, head to L/2;
    ``render_gl3.c``), so the connector runs to ``tail + 2 (tip - tail)``."""
    tail, tip = np.asarray(tail, float), np.asarray(tip, float)
    add_connector(scene, mujoco.mjtGeom.mjGEOM_ARROW, width, tail, 2.0 * tip - tail, rgba)


def add_sequence_markers(scene: mujoco.MjvScene, sequence: Sequence, start: dict) -> None:
    """Append ghost markers of ``sequence`` to ``scene``; ``start`` maps frames to their
    start positions (3,) [m] (the first segment of each frame's path starts there)."""
    last = dict(start)
    n = len(sequence.phases)
    for phase in sequence.phases:
        alpha = 0.35 + 0.45 * (phase.index + 1) / n
        for c in phase.contacts:
            add_marker(
                scene,
                mujoco.mjtGeom.mjGEOM_SPHERE,
                [0.035, 0, 0],
                c.position,
                frame_colour(c.frame, alpha),
            )
            tip = c.position + 0.12 * c.normal
            add_connector(
                scene,
                mujoco.mjtGeom.mjGEOM_ARROW,
                0.008,
                c.position,
                tip,
                frame_colour(c.frame, 0.9),
            )
        for g in phase.goals:
            rgba = frame_colour(g.frame, alpha)
            add_marker(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [0.025, 0, 0], g.position, rgba)
            if g.frame in last:
                add_connector(
                    scene, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.004, last[g.frame], g.position, rgba
                )
            last[g.frame] = g.position


def caption_image(img: np.ndarray, lines: list[str]) -> np.ndarray:
    """``img`` (H, W, 3) uint8 with ``lines`` of text on a dark band across its top."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    draw.rectangle([0, 0, im.width, 14 * len(lines) + 8], fill=(20, 22, 26))
    for i, line in enumerate(lines):
        draw.text((8, 4 + 14 * i), line, fill=(235, 235, 235))
    return np.asarray(im)


def _check_gl_backend() -> None:
    """Refuse early where MuJoCo's GLFW fallback would abort the process (no display)."""
    backend = getattr(getattr(mujoco, "GLContext", None), "__module__", "")
    if backend.endswith("glfw") and not os.environ.get("DISPLAY"):
        raise CwbpError(
            "cannot render offscreen (MuJoCo chose its GLFW backend and there is no display: "
            "mujoco was imported before MUJOCO_GL was set, or MUJOCO_GL=glfw); import cwbp_gym "
            "before mujoco, or set MUJOCO_GL=egl (GPU or Mesa EGL) or MUJOCO_GL=osmesa "
            "(apt install libosmesa6) in the environment"
        )


def open_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """An offscreen `mujoco.Renderer` of ``width`` x ``height`` [px] (the model's offscreen
    buffer is enlarged to fit); `CwbpError` naming the ``MUJOCO_GL`` fix if none opens."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    _check_gl_backend()
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # mujoco raises several types when no GL context exists
        raise CwbpError(
            f"cannot render offscreen ({exc}); set MUJOCO_GL=egl (GPU or Mesa EGL) or "
            "MUJOCO_GL=osmesa (apt install libosmesa6) before importing cwbp_gym"
        ) from exc


def render_testbed(
    testbed: Testbed | str,
    out: str | Path,
    *,
    sequence: Sequence | str | None = None,
    width: int = 960,
    height: int = 720,
    caption: bool = True,
) -> Path:
    """Render ``testbed`` (the G1 at its nominal start; ``sequence``'s targets as ghost
    markers) to the PNG file ``out``; returns its path. `CwbpError` if no OpenGL backend."""
    from PIL import Image

    tb = load_testbed(testbed) if isinstance(testbed, str) else testbed
    seq = load_sequence(sequence) if isinstance(sequence, str) else sequence
    if seq is not None and seq.testbed != tb.name:
        raise CwbpError(
            f"sequence {seq.name!r} belongs to testbed {seq.testbed!r}, not {tb.name!r}"
        )
    model = build_scene_model(tb)
    if seq is not None:  # see the markers behind walls
        ids = env_geom_ids(model)
        model.geom_rgba[ids, 3] = np.minimum(model.geom_rgba[ids, 3], 0.7)
    data = mujoco.MjData(model)
    data.qpos[:] = nominal_qpos(model, tb)
    mujoco.mj_forward(model, data)
    renderer = open_renderer(model, width, height)
    try:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = tb.view.lookat
        cam.distance, cam.azimuth, cam.elevation = (
            tb.view.distance,
            tb.view.azimuth,
            tb.view.elevation,
        )
        renderer.update_scene(data, camera=cam)
        if seq is not None:
            start = {s: data.site(s).xpos.copy() for s in g1.PLANNING_FRAME_NAMES}
            add_sequence_markers(renderer.scene, seq, start)
        img = renderer.render()
    finally:
        renderer.close()
    if caption:
        from cwbp_gym.confinement import confinement

        c = confinement(tb)
        ref = "" if c.paper_value is None else f" (reference {c.paper_value:g})"
        lines = [f"{tb.name}: {tb.description}", f"C_r = {c.ratio:.2f}{ref}"]
        if seq is not None:
            lines.append(
                f"sequence {seq.name}: {seq.duration:g} s, {len(seq.phases)} phases, knees "
                f"'{seq.knee_style}'  |  feet yellow, palms red, knees blue, torso green"
            )
        img = caption_image(img, lines)
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
        path, optimize=True
    )
    return path
