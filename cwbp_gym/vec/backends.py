"""Physics backends of the batched env: many worlds of one scene, state and derived fields
as torch tensors with a leading world axis ``(num_envs, ...)`` on the backend's device.

`MujocoBatchBackend` steps C MuJoCo worlds on all CPU threads (`mujoco.batch.Batch`,
bit-identical to a loop over `mujoco.mj_step`; float64 tensors sharing the batch's
memory). `cwbp_gym.vec.warp_backend.WarpBackend` steps MuJoCo Warp worlds on a GPU or a
CPU device (float32, zero-copy through ``wp.to_torch``). Both expose the same fields and
methods, listed on `Backend`.
"""

from __future__ import annotations

import abc
import warnings
from typing import Any

import mujoco
import mujoco.batch
import numpy as np
import torch

__all__ = ["Backend", "MujocoBatchBackend"]

#: The MjData fields the env reads after a step, and those it writes before one.
DERIVED_FIELDS: tuple[str, ...] = (
    "xipos",
    "subtree_com",
    "site_xpos",
    "sensordata",
    "actuator_force",
)
STATE_FIELDS: tuple[str, ...] = ("qpos", "qvel", "ctrl", "qfrc_applied", "xfrc_applied", "time")


class Backend(abc.ABC):
    """``num_envs`` worlds of ``model``. Tensors (world axis first): ``qpos`` (B, nq),
    ``qvel`` (B, nv), ``ctrl`` (B, nu), ``qfrc_applied`` (B, nv), ``xfrc_applied``
    (B, nbody, 6), ``time`` (B,) (state, writable in place) and ``xipos`` (B, nbody, 3),
    ``subtree_com`` (B, nbody, 3), ``site_xpos`` (B, nsite, 3), ``sensordata``
    (B, nsensordata), ``actuator_force`` (B, nu) (derived: positions and CoMs at the
    current state, sensors and actuator forces of the last substep). Per-world model
    fields: ``geom_friction`` (B, ngeom, 3), ``body_mass`` (B, nbody) [kg],
    ``body_inertia`` (B, nbody, 3) [kg m²] (write through `set_model`)."""

    num_envs: int
    device: torch.device
    dtype: torch.dtype
    torch_stream: Any = None  # CUDA: the torch stream the physics runs on
    qpos: torch.Tensor
    qvel: torch.Tensor
    ctrl: torch.Tensor
    qfrc_applied: torch.Tensor
    xfrc_applied: torch.Tensor
    time: torch.Tensor
    xipos: torch.Tensor
    subtree_com: torch.Tensor
    site_xpos: torch.Tensor
    sensordata: torch.Tensor
    actuator_force: torch.Tensor
    geom_friction: torch.Tensor
    body_mass: torch.Tensor
    body_inertia: torch.Tensor

    @abc.abstractmethod
    def rotation(self, body: int) -> torch.Tensor:
        """(B, 3, 3) rotation of ``body`` (body -> world) at the current state."""

    @abc.abstractmethod
    def step(self, nstep: int) -> torch.Tensor:
        """Advance every world by ``nstep`` physics steps, then compute its kinematics and
        CoMs at the new state. Returns (B,) bool: the worlds that went unstable (non-finite
        state, MuJoCo's automatic reset on a bad acceleration, a failed call, or a
        constraint/contact buffer overflow); their state is meaningless until reset."""

    @abc.abstractmethod
    def reset(
        self, ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor, ctrl: torch.Tensor
    ) -> None:
        """Worlds ``ids`` (n,) to fresh data at ``qpos`` (n, nq), ``qvel`` (n, nv) with
        targets ``ctrl`` (n, nu), time 0, no applied forces, kinematics computed."""

    @abc.abstractmethod
    def set_model(
        self,
        ids: torch.Tensor,
        friction: torch.Tensor,
        geoms: np.ndarray,
        mass: torch.Tensor,
        inertia: torch.Tensor,
        bodies: np.ndarray,
    ) -> None:
        """Per-world model fields of worlds ``ids`` (n,): the sliding friction (n, k) of
        the k ``geoms``, the masses (n, k) [kg] and principal inertias (n, k, 3) [kg m²] of
        ``bodies``; the derived constants follow (``mj_setConst``)."""


def _tensor(array: np.ndarray) -> torch.Tensor:
    """A torch view of a live batch array (derived fields are read-only NumPy views: the
    env never writes them, so the view shares their memory)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "The given NumPy array is not writable"
        return torch.from_numpy(array)


class MujocoBatchBackend(Backend):
    """C MuJoCo worlds stepped by `mujoco.batch.Batch` on ``nthread`` threads (0: all)."""

    def __init__(self, model: mujoco.MjModel, num_envs: int, *, nthread: int = 0) -> None:
        self.model = model
        self.num_envs = num_envs
        self.device, self.dtype = torch.device("cpu"), torch.float64
        self.batch = mujoco.batch.Batch(model, nsim=num_envs, nthread=nthread)
        for name in (*STATE_FIELDS, *DERIVED_FIELDS):
            setattr(self, name, _tensor(self.batch.bind(name)))
        self._xmat = _tensor(self.batch.bind("xmat"))
        self.geom_friction = torch.from_numpy(self.batch.expand("geom_friction"))
        self.body_mass = torch.from_numpy(self.batch.expand("body_mass"))
        self.body_inertia = torch.from_numpy(self.batch.expand("body_inertia"))
        self.batch.forward()
        self._dt = float(model.opt.timestep)
        self.last_error = ""

    def rotation(self, body: int) -> torch.Tensor:
        return self._xmat[:, body].reshape(-1, 3, 3)

    def step(self, nstep: int) -> torch.Tensor:
        t_expected = self.time + nstep * self._dt
        failed = np.zeros(self.num_envs, dtype=bool)
        try:
            self.batch.step(nstep=nstep, stage=mujoco.mjtStage.mjSTAGE_POS)
        except mujoco.batch.SimulationError as exc:
            failed[exc.ids] = True
            self.last_error = str(exc)
        finite = torch.isfinite(self.qpos.sum(1) + self.qvel.sum(1))  # NaN/inf propagate
        # MuJoCo resets a world whose acceleration went bad (mjWARN_BADQACC): time rewinds
        rewound = self.time < t_expected - 0.5 * self._dt
        return ~finite | rewound | torch.from_numpy(failed)

    def reset(
        self, ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor, ctrl: torch.Tensor
    ) -> None:
        idx = ids.numpy()
        self.batch.reset(idx, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[ids] = qpos.to(self.dtype)
        self.qvel[ids] = qvel.to(self.dtype)
        self.ctrl[ids] = ctrl.to(self.dtype)
        self.batch.forward(idx)

    def set_model(
        self,
        ids: torch.Tensor,
        friction: torch.Tensor,
        geoms: np.ndarray,
        mass: torch.Tensor,
        inertia: torch.Tensor,
        bodies: np.ndarray,
    ) -> None:
        g, b = torch.from_numpy(geoms), torch.from_numpy(bodies)
        self.geom_friction[ids[:, None], g[None, :], 0] = friction.to(self.dtype)
        self.body_mass[ids[:, None], b[None, :]] = mass.to(self.dtype)
        self.body_inertia[ids[:, None], b[None, :]] = inertia.to(self.dtype)
        self.batch.set_const(ids.numpy())
