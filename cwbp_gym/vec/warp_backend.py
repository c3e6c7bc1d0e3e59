"""MuJoCo Warp worlds (GPU, or a CPU device for tests): the `Backend` of the batched env
on ``cuda:N`` (optional extra ``warp``: ``mujoco-warp``, ``warp-lang``).

Buffer sizes are derived from the scene, not guessed: C MuJoCo runs ``mj_forward`` at
every reference state of the plans (the states the worlds are reset to and track) and
the largest contact count ``ncon`` and constraint row count ``nefc`` seen, times
`HEADROOM` (a tracking error or a fall touches more than the plan does), become
``nconmax`` and ``njmax`` (MuJoCo Warp's own defaults overflow on the G1 and give NaN).
A world whose constraint rows reach ``njmax`` is reported unstable; when the shared
contact pool overflows, the worlds holding the most contacts are.
"""

from __future__ import annotations

import gc
from collections.abc import Iterable

import mujoco
import numpy as np
import torch

from cwbp_gym.vec.backends import DERIVED_FIELDS, Backend

__all__ = ["DERIVED_CONSTANTS", "HEADROOM", "RANDOMISED", "WarpBackend", "buffer_sizes"]

#: Margin of the derived buffer sizes over the largest counts seen on the plans.
HEADROOM = 4
#: Model fields drawn per world, and the constants `mujoco_warp.set_const` derives from
#: them (per world too: the CoM divides by the subtree mass, the solver reads the
#: inverse weights).
RANDOMISED: tuple[str, ...] = ("geom_friction", "body_mass", "body_inertia")
DERIVED_CONSTANTS: tuple[str, ...] = (
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "actuator_acc0",
)


def buffer_sizes(
    model: mujoco.MjModel, states: Iterable[np.ndarray], headroom: int = HEADROOM
) -> tuple[int, int]:
    """(nconmax, njmax) per world: ``headroom`` × the largest ``ncon`` and ``nefc`` of
    ``mj_forward`` at the given qpos rows (each (nq,)), at least 16 and 64."""
    data = mujoco.MjData(model)
    ncon = nefc = 0
    for qpos in states:
        data.qpos[:] = qpos
        mujoco.mj_forward(model, data)
        ncon, nefc = max(ncon, data.ncon), max(nefc, data.nefc)
    return max(16, headroom * ncon), max(64, headroom * nefc)


def _torch_device(device: str) -> torch.device:
    return torch.device("cpu") if device == "cpu" else torch.device(device)


class WarpBackend(Backend):
    """``num_envs`` MuJoCo Warp worlds of ``model`` on ``device`` ("cpu" or "cuda:N").
    Friction, masses and inertias are batched model fields (one row per world); on a
    CUDA device the physics step is captured once as a CUDA graph (with Warp's memory
    pool) and torch works on Warp's stream (``torch_stream``)."""

    def __init__(
        self, model: mujoco.MjModel, num_envs: int, *, device: str, nconmax: int, njmax: int
    ) -> None:
        import mujoco_warp as mjw
        import warp as wp

        self._mjw, self._wp = mjw, wp
        self.model = model
        self.num_envs = num_envs
        self.device, self.dtype = _torch_device(device), torch.float32
        self.nconmax, self.njmax = nconmax, njmax
        with wp.ScopedDevice(device):
            batched = dict.fromkeys((*RANDOMISED, *DERIVED_CONSTANTS), num_envs)
            self.m = mjw.put_model(model, batch_sizes=batched)
            self.m.opt.warn_overflow = 0  # overflows are detected per world below
            self.d = mjw.make_data(model, nworld=num_envs, nconmax=nconmax, njmax=njmax)
        self.wp_device = device  # Warp's name of the device
        if self.device.type == "cuda":  # torch's ops on this stream stay ordered with Warp's
            self.torch_stream = wp.stream_to_torch(wp.get_stream(device))
        # graph capture needs Warp's memory pool (the step allocates temporaries)
        self._use_graph = self.device.type == "cuda" and wp.is_mempool_enabled(device)
        for name in ("qpos", "qvel", "ctrl", "qfrc_applied", "time", *DERIVED_FIELDS):
            setattr(self, name, wp.to_torch(getattr(self.d, name)))
        self.xfrc_applied = wp.to_torch(self.d.xfrc_applied)  # (B, nbody, 6) spatial vectors
        self._xquat = wp.to_torch(self.d.xquat)  # (B, nbody, 4) w, x, y, z
        self.geom_friction = wp.to_torch(self.m.geom_friction)
        self.body_mass = wp.to_torch(self.m.body_mass)
        self.body_inertia = wp.to_torch(self.m.body_inertia)
        self._nefc = wp.to_torch(self.d.nefc)
        self._nacon = wp.to_torch(self.d.nacon)
        self._worldid = wp.to_torch(self.d.contact.worldid)
        self._dt = float(model.opt.timestep)
        self._graph: dict[int, object] = {}
        self._mask = torch.zeros(num_envs, dtype=torch.bool, device=self.device)
        self._mask_wp = wp.from_torch(self._mask)
        with wp.ScopedDevice(device):
            mjw.forward(self.m, self.d)

    def rotation(self, body: int) -> torch.Tensor:
        w, x, y, z = self._xquat[:, body].unbind(-1)
        return torch.stack(
            [
                torch.stack(
                    [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1
                ),
                torch.stack(
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1
                ),
                torch.stack(
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1
                ),
            ],
            -2,
        )

    def _substeps(self, nstep: int) -> None:
        mjw = self._mjw
        for _ in range(nstep):
            mjw.step(self.m, self.d)
        mjw.kinematics(self.m, self.d)
        mjw.com_pos(self.m, self.d)

    def _capture(self, nstep: int) -> object:
        """The CUDA graph of `_substeps` (the garbage collector paused: finalising a stale
        graph while capturing would record its destructor into the new one)."""
        enabled = gc.isenabled()
        gc.disable()
        try:
            with self._wp.ScopedCapture() as capture:
                self._substeps(nstep)
        finally:
            if enabled:
                gc.enable()
        return capture.graph

    def step(self, nstep: int) -> torch.Tensor:
        wp = self._wp
        with wp.ScopedDevice(self.wp_device):
            if self._use_graph:
                if nstep not in self._graph:
                    self._graph[nstep] = self._capture(nstep)
                wp.capture_launch(self._graph[nstep])
            else:
                self._substeps(nstep)
        bad = ~torch.isfinite(self.qpos.sum(1) + self.qvel.sum(1))  # NaN/inf propagate
        bad |= self._nefc >= self.njmax
        n = self._nacon[0]
        if bool(n >= self.nconmax * self.num_envs):  # the shared contact pool overflowed
            counts = torch.bincount(self._worldid[: int(n)].long(), minlength=self.num_envs)
            bad |= counts >= self.nconmax
        return bad

    def reset(
        self, ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor, ctrl: torch.Tensor
    ) -> None:
        mjw, wp = self._mjw, self._wp
        ids = ids.to(self.device)
        self._mask.zero_()
        self._mask[ids] = True
        with wp.ScopedDevice(self.wp_device):
            mjw.reset_data(self.m, self.d, reset=self._mask_wp)
            self.qpos[ids] = qpos.to(self.device, self.dtype)
            self.qvel[ids] = qvel.to(self.device, self.dtype)
            self.ctrl[ids] = ctrl.to(self.device, self.dtype)
            mjw.forward(self.m, self.d)

    def set_model(
        self,
        ids: torch.Tensor,
        friction: torch.Tensor,
        geoms: np.ndarray,
        mass: torch.Tensor,
        inertia: torch.Tensor,
        bodies: np.ndarray,
    ) -> None:
        ids = ids.to(self.device)
        g = torch.as_tensor(geoms, device=self.device)
        b = torch.as_tensor(bodies, device=self.device)
        self.geom_friction[ids[:, None], g[None, :], 0] = friction.to(self.device, self.dtype)
        self.body_mass[ids[:, None], b[None, :]] = mass.to(self.device, self.dtype)
        self.body_inertia[ids[:, None], b[None, :]] = inertia.to(self.device, self.dtype)
        with self._wp.ScopedDevice(self.wp_device):
            self._mjw.set_const(self.m, self.d)
