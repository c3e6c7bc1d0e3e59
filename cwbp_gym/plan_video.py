"""The planned motion itself: a kinematic video and a poster of a dataset's plan
(``cwbp-gym render-plan``).

Frame k shows time ``t_k = k / fps`` (k = 0..floor(duration · fps), real time): the plan
is resampled as the envs track it (`cwbp_gym.envs.reference.build_reference`: knots
interpolated, the base quaternion turned from Pinocchio's (x, y, z, w) to MuJoCo's
(w, x, y, z)), the state of its testbed scene is set from it and MuJoCo runs forward
kinematics only: nothing is simulated. Drawn on the scene:

* active contacts: a sphere on each end effector in contact in the current phase (feet
  yellow, palms red);
* planned contact forces on the robot [N] (world), as arrows from the end effectors,
  `ARROW_PER_WEIGHT` metres long per body weight m g; forces under 2 % of m g and plans
  without forces (kinematic guide plans) draw none;
* with ``ghost``: the Stage 1-2 frame guides (the Bezier paths of the 7 planning frames)
  as thin lines, and each guide's point at ``t_k`` as a small sphere (knees blue, torso
  green);
* a caption: plan, kind, verdict (infeasible plans are rendered, labelled so), phase,
  time and contacts.

Views: the robot's tracking camera ``track`` and, with ``side``, a side camera looking
along +y at the CoM, joined left to right. The poster is one panel per contact phase,
at the phase's middle, joined left to right under a title band.
"""

from __future__ import annotations

import itertools
import os
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from cwbp_gym.dataset import Dataset, Plan, RobotLayout, load_dataset
from cwbp_gym.envs.reference import TRACKED_FRAMES, Reference, build_reference
from cwbp_gym.errors import CwbpError, DatasetError
from cwbp_gym.registry import load_testbed
from cwbp_gym.robot import g1
from cwbp_gym.scenes import build_scene_model, env_geom_ids
from cwbp_gym.scenes.render import (
    add_arrow,
    add_connector,
    add_marker,
    caption_image,
    frame_colour,
    open_renderer,
)

__all__ = [
    "ARROW_PER_WEIGHT",
    "PlanRender",
    "PlanRenderer",
    "load_plan",
    "phase_key_frames",
    "render_plan",
    "render_poster",
    "verdict",
]

#: [m] arrow length of a contact force equal to the robot's weight m g.
ARROW_PER_WEIGHT = 0.5
_XRAY = 0.6  # opacity of the markers drawn over what hides them
_MIN_FORCE = 0.02  # [m g] smaller forces draw no arrow
_SIDE_VIEW = (90.0, -8.0, 2.8)  # azimuth [deg], elevation [deg], distance [m] of the side view
_POSTER_ZOOM = 1.5  # poster panels: the views magnified (the robot fills ~2/3 of the height)
_GUIDE_SAMPLES = 80  # points per guide polyline
_FORCE_RGBA = np.array([0.1, 0.95, 0.95, 1.0], dtype=np.float32)  # cyan: apart from every marker
_ABBREV = {"left_foot": "LF", "right_foot": "RF", "left_palm": "LP", "right_palm": "RP"}
_LEGEND = "kinematic playback (no physics); spheres: active contacts, arrows: planned force"


def verdict(plan: Plan) -> str:
    """``"feasible"`` or ``"INFEASIBLE: <reason>"`` (the independent check's verdict)."""
    f = plan.feasibility
    return "feasible" if f.feasible else f"INFEASIBLE: {f.reason}"


def load_plan(
    source: str | os.PathLike[str] | Dataset, plan: int | str = 0
) -> tuple[Plan, RobotLayout]:
    """Plan ``plan`` (index among all the file's plans, feasible or not, in file order; or
    a job id) of ``source`` (a `Dataset`, a path or a registry name) and the file's layout.
    `DatasetError` for a missing or broken dataset or an unknown plan (listing the plans)."""
    ds = source if isinstance(source, Dataset) else load_dataset(source, feasible=None)
    plans = ", ".join(f"{i} {p.sequence} ({p.job_id})" for i, p in enumerate(ds.plans))
    if isinstance(plan, str) and not plan.isdigit():
        if all(p.job_id != plan for p in ds.plans):
            raise DatasetError(f"{ds.source}: no plan with job id {plan!r}; its plans: {plans}")
        return ds[plan], ds.meta.layout
    i = int(plan)
    if not 0 <= i < len(ds):
        raise DatasetError(
            f"{ds.source}: no plan {i}; it holds {len(ds)} plan(s)"
            + (f", indices 0..{len(ds) - 1}: {plans}" if len(ds) else "")
        )
    return ds[i], ds.meta.layout


def _locked_joints(layout: RobotLayout) -> tuple[str, ...]:
    """The G1 joints the layout's plans were made without; `DatasetError` if not a G1's."""
    locked = tuple(j for j in g1.JOINT_NAMES if j not in layout.joint_names)
    if tuple(layout.joint_names) != g1.actuated_joints(locked):
        raise DatasetError(
            f"plans laid out for joints {layout.joint_names} are not of the G1 "
            f"(its joints: {g1.JOINT_NAMES})"
        )
    return locked


def _site_ids(model: mujoco.MjModel, names: tuple[str, ...]) -> np.ndarray:
    return np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in names])


def phase_key_frames(ref: Reference, fps: float) -> np.ndarray:
    """Frame index (P,) of each contact phase's middle, for phases the frames reach."""
    t = np.arange(ref.n_steps + 1) / fps
    keys = []
    for p in np.unique(ref.phase):
        span = t[ref.phase == p]
        keys.append(int(np.argmin(np.abs(t - (span[0] + span[-1]) / 2.0))))
    return np.array(keys, dtype=int)


class PlanRenderer:
    """Frames of one plan played kinematically in its testbed scene at ``fps`` [1/s]
    (``width`` x ``height`` [px] per view; ``side`` adds the side view, ``ghost`` the
    frame guides, ``antialias`` 4x multisampling, ``zoom`` >= 1 magnifies each view about
    its centre: rendered ``zoom`` times larger and cropped). Holds the MuJoCo model, data and
    offscreen renderer: `close` it, or use it as a context manager. `RegistryError` for an
    unknown testbed, `DatasetError` for plans of another robot, `CwbpError` for a bad
    size or rate and where no offscreen OpenGL exists."""

    def __init__(
        self,
        plan: Plan,
        layout: RobotLayout,
        *,
        fps: float = 30.0,
        width: int = 640,
        height: int = 480,
        side: bool = False,
        ghost: bool = False,
        antialias: bool = True,
        zoom: float = 1.0,
    ) -> None:
        if not fps > 0 or width < 16 or height < 16 or not zoom >= 1.0:
            raise CwbpError(
                f"need fps > 0, at least 16 x 16 px and zoom >= 1; got fps {fps}, "
                f"{width}x{height} px, zoom {zoom}"
            )
        self.plan, self.fps, self.side, self.ghost = plan, float(fps), side, ghost
        self.model = build_scene_model(load_testbed(plan.testbed), _locked_joints(layout))
        ids = env_geom_ids(self.model)  # see palms and knees behind the obstacles
        self.model.geom_rgba[ids, 3] = np.minimum(self.model.geom_rgba[ids, 3], 0.6)
        self.model.light_castshadow[:] = 0  # shadows cost 5x the frame time on Mesa's CPU GL
        self.model.vis.quality.offsamples = 4 if antialias else 0  # 4x MSAA: 2.5x the time
        self.data = mujoco.MjData(self.model)
        self.root = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
        self.weight = float(self.model.body_subtreemass[self.root] * -self.model.opt.gravity[2])
        self.ref = build_reference(
            plan, self.model, dt=1.0 / self.fps, root=self.root,
            ee_sites=_site_ids(self.model, TRACKED_FRAMES), lookahead_steps=(0,),
            weight=self.weight, end_effectors=layout.end_effectors,
        )  # fmt: skip
        self._ee_sites = _site_ids(self.model, g1.END_EFFECTORS)
        self._guides = {
            name: r.evaluate(np.linspace(r.segment_times[0], r.segment_times[-1], _GUIDE_SAMPLES))
            for name, r in plan.frame_refs.items()
        }
        self._size = (width, height)
        self._renderer = open_renderer(self.model, round(width * zoom), round(height * zoom))
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._camera.azimuth, self._camera.elevation, self._camera.distance = _SIDE_VIEW
        self._markers_only = mujoco.MjvOption()
        self._markers_only.geomgroup[:] = 0
        self._markers_only.sitegroup[:] = 0

    @property
    def n_frames(self) -> int:
        """Frames of the whole plan: floor(duration · fps) + 1."""
        return self.ref.n_steps + 1

    @property
    def scene(self) -> mujoco.MjvScene:
        """The scene of the last pass rendered: the markers of the last view alone."""
        return self._renderer.scene

    def set_state(self, k: int) -> None:
        """Set the MuJoCo state to the plan's at ``t_k`` and run forward kinematics."""
        self.data.qpos[:] = self.ref.qpos[k]
        self.data.qvel[:] = self.ref.qvel[k]
        mujoco.mj_forward(self.model, self.data)

    def arrows(self, k: int) -> dict[str, np.ndarray]:
        """Force arrows of frame ``k`` (after `set_state`): end effector -> (2, 3) [m] tail
        (its site) and tip; empty where the plan stores no forces."""
        pos = self.data.site_xpos[self._ee_sites]  # (4, 3) END_EFFECTORS order
        force = self.ref.force[k]  # (4, 3) [N]
        big = np.linalg.norm(force, axis=1) >= _MIN_FORCE * self.weight
        tips = pos + ARROW_PER_WEIGHT * force / self.weight
        return {ee: np.stack([pos[e], tips[e]]) for e, ee in enumerate(g1.END_EFFECTORS) if big[e]}

    def _decorate(self, k: int) -> None:
        """Append the contact, force and guide markers of frame ``k`` to the scene."""
        scn, sphere = self._renderer.scene, mujoco.mjtGeom.mjGEOM_SPHERE
        for e, ee in enumerate(g1.END_EFFECTORS):
            if self.ref.active[k, e]:
                pos = self.data.site_xpos[self._ee_sites[e]]
                add_marker(scn, sphere, [0.045, 0, 0], pos, frame_colour(ee, 0.85))
        for tail, tip in self.arrows(k).values():
            add_arrow(scn, 0.02, tail, tip, _FORCE_RGBA)
        if not self.ghost:
            return
        for name, pts in self._guides.items():
            rgba = frame_colour(name, 0.45)
            for a, b in itertools.pairwise(pts):
                add_connector(scn, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.004, a, b, rgba)
            now = self.plan.frame_refs[name].evaluate(k / self.fps)[0]
            add_marker(scn, sphere, [0.022, 0, 0], now, frame_colour(name, 0.85))

    def _view(self, k: int, camera: str | mujoco.MjvCamera) -> np.ndarray:
        """One view of frame ``k``, markers x-rayed: a second pass draws the markers alone
        and blends them over what hides them (a force arrow runs up the shin it pushes)."""
        r = self._renderer
        r.update_scene(self.data, camera=camera)
        self._decorate(k)
        img = r.render()
        r.update_scene(self.data, camera=camera, scene_option=self._markers_only)
        self._decorate(k)
        over = r.render()
        mask = over.max(axis=2) > 24  # marker pixels (emissive) on the black background
        img[mask] = ((1.0 - _XRAY) * img[mask] + _XRAY * over[mask]).astype(np.uint8)
        (w, h), (H, W) = self._size, img.shape[:2]
        return img[(H - h) // 2 : (H - h) // 2 + h, (W - w) // 2 : (W - w) // 2 + w]

    def caption(self, k: int) -> list[str]:
        """Caption lines of frame ``k``: plan and verdict, time and phase, legend."""
        p, ref = self.plan, self.ref
        on = [_ABBREV.get(e, e) for e, a in zip(g1.END_EFFECTORS, ref.active[k], strict=True) if a]
        return [
            f"{p.testbed} / {p.sequence}  plan {p.job_id} ({p.plan_kind}, {verdict(p)})",
            f"t = {k / self.fps:5.2f} / {p.duration:.2f} s   phase {ref.phase[k] + 1}/"
            f"{p.n_phases}   contacts {' '.join(on) or 'none'}",
            f"{_LEGEND}, {ARROW_PER_WEIGHT:g} m = m g" + ("; lines: guides" if self.ghost else ""),
        ]

    def render(self, k: int, *, caption: bool = True) -> np.ndarray:
        """Frame ``k`` (0 <= k < `n_frames`): (height, width or 2 width, 3) uint8."""
        if not 0 <= k < self.n_frames:
            raise IndexError(f"frame {k} outside 0..{self.n_frames - 1}")
        self.set_state(k)
        views = [self._view(k, "track")]
        if self.side:
            self._camera.lookat[:] = self.data.subtree_com[self.root]
            views.append(self._view(k, self._camera))
        img = np.concatenate(views, axis=1)
        return caption_image(img, _fit(self.caption(k), img.shape[1])) if caption else img

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> PlanRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _fit(lines: list[str], width: int) -> list[str]:
    """``lines`` cut to what the caption font fits in ``width`` [px] (~6 px a character)."""
    n = max(8, (width - 12) // 6)
    return [line if len(line) <= n else line[: n - 3] + "..." for line in lines]


def _titled(img: np.ndarray, lines: list[str]) -> np.ndarray:
    """``img`` under a caption band of ``lines`` (the band adds rows; nothing is covered)."""
    band = np.zeros((14 * len(lines) + 8, img.shape[1], 3), dtype=np.uint8)
    return np.concatenate([caption_image(band, _fit(lines, img.shape[1])), img], axis=0)


def render_poster(renderer: PlanRenderer, out: str | Path) -> Path:
    """Write the poster of ``renderer``'s plan to the PNG ``out``: one panel per contact
    phase at its middle (phase, time and contacts above each), under the plan's title."""
    from PIL import Image

    panels = []
    for k in phase_key_frames(renderer.ref, renderer.fps):
        _, when, _ = renderer.caption(int(k))
        panels.append(_titled(renderer.render(int(k), caption=False), [when.strip()]))
    p = renderer.plan
    title = [
        f"{p.testbed} / {p.sequence}  plan {p.job_id}: {p.plan_kind}, {p.duration:g} s, "
        f"{p.n_phases} phases, {verdict(p)}",
        f"{_LEGEND} ({ARROW_PER_WEIGHT:g} m = m g); feet yellow, palms red"
        + ("; lines: Stage 1-2 guides" if renderer.ghost else ""),
    ]
    img = _titled(np.concatenate(panels, axis=1), title)
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path, optimize=True)  # full colour: a palette loses the markers
    return path


@dataclass(frozen=True, kw_only=True)
class PlanRender:
    """What `render_plan` wrote."""

    plan: Plan
    video: Path | None  # MP4 (a GIF without imageio-ffmpeg); None when not asked for
    poster: Path | None  # PNG; None when not asked for
    frames: int  # video frames written (0 without a video)
    fps: float  # [1/s] video frame rate (real time)
    seconds: float  # [s] wall time of the rendering


def render_plan(
    source: str | os.PathLike[str] | Dataset,
    plan: int | str = 0,
    *,
    out: str | Path | None,
    poster: str | Path | None = None,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    side: bool = False,
    ghost: bool = False,
    panel: tuple[int, int] = (400, 300),
) -> PlanRender:
    """Render plan ``plan`` of ``source`` (see `load_plan`) kinematically: the video to
    ``out`` (``width`` x ``height`` [px] per view, ``fps`` [1/s], real time; without
    multisampling, 2.5x faster on Mesa's CPU OpenGL) and the poster to ``poster``
    (``panel`` = (width, height) [px] per phase, multisampled, views magnified 1.5x);
    either may be None."""
    from cwbp_gym.replay import write_video

    if out is None and poster is None:
        raise CwbpError("nothing to render: give out (the video), poster, or both")
    t0, (p, layout) = time.perf_counter(), load_plan(source, plan)
    video, frames, poster_path = None, 0, None
    if out is not None:
        with PlanRenderer(p, layout, fps=fps, width=width, height=height, side=side,
                          ghost=ghost, antialias=False) as r:  # fmt: skip
            video = write_video((r.render(k) for k in range(r.n_frames)), Path(out), fps=fps)
            frames = r.n_frames
    if poster is not None:
        with PlanRenderer(p, layout, fps=fps, width=panel[0], height=panel[1], side=side,
                          ghost=ghost, zoom=_POSTER_ZOOM) as r:  # fmt: skip
            poster_path = render_poster(r, poster)
    return PlanRender(plan=p, video=video, poster=poster_path, frames=frames, fps=fps,
                      seconds=time.perf_counter() - t0)  # fmt: skip
