"""Every reference of the dataset, resampled once (by the single env's `build_reference`)
and stacked on the device: ``(n_plans, N_max + 1, ...)``, each plan padded past its last
step with that step, so that a world's reference is one gather ``field[plan, step]``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cwbp_gym.envs.base import G1TrackBase
from cwbp_gym.envs.observations import REFERENCE_KEYS

__all__ = ["STEP_FIELDS", "PlanBank"]

#: `Reference` fields the batched env gathers at a world's step.
STEP_FIELDS: tuple[str, ...] = (
    *REFERENCE_KEYS,
    "qpos",
    "qvel",
    "rot",
    "force",
    "normal",
    "active",
    "tau",
)


@dataclass(frozen=True, eq=False)
class PlanBank:
    """Stacked references; tensors on one device, floats of the env's dtype."""

    fields: dict[str, torch.Tensor]  # name -> (P, N_max + 1, ...)
    flat: dict[str, torch.Tensor]  # name -> (P (N_max + 1), ...), the same memory
    n_steps: torch.Tensor  # (P,) long, N of each plan
    has_forces: torch.Tensor  # (P,) float 1 where the plan has contact forces
    start_xy: torch.Tensor  # (P, 2) [m] initial base (x, y)
    sequence: torch.Tensor  # (P,) long, index of the plan's contact sequence
    n_sequences: int

    @classmethod
    def build(cls, env: G1TrackBase, device: torch.device, dtype: torch.dtype) -> PlanBank:
        """All plans of ``env`` (its references, in ``env.plans`` order)."""
        refs = [env.reference(i) for i in range(len(env.plans))]
        n_max = max(r.n_steps for r in refs)
        fields = {}
        for name in STEP_FIELDS:
            rows = []
            for r in refs:
                a = getattr(r, name)
                pad = np.repeat(a[-1:], n_max - r.n_steps, axis=0)
                rows.append(np.concatenate([a, pad], axis=0))
            arr = np.stack(rows)
            kind = torch.bool if arr.dtype == bool else dtype
            fields[name] = torch.as_tensor(arr, device=device).to(kind)
        sequences = sorted({p.sequence for p in env.plans})
        return cls(
            fields=fields,
            flat={n: f.reshape(-1, *f.shape[2:]) for n, f in fields.items()},
            n_steps=torch.tensor([r.n_steps for r in refs], device=device),
            has_forces=torch.tensor(
                [p.contact_forces is not None for p in env.plans], device=device, dtype=dtype
            ),
            start_xy=torch.as_tensor(
                np.stack([p.initial_base_xy for p in env.plans]), device=device
            ).to(dtype),
            sequence=torch.tensor([sequences.index(p.sequence) for p in env.plans], device=device),
            n_sequences=len(sequences),
        )

    def at(
        self, plan: torch.Tensor, step: torch.Tensor, names: tuple[str, ...] = STEP_FIELDS
    ) -> dict[str, torch.Tensor]:
        """The fields ``names`` at ``(plan, step)`` (each (B,)): name -> (B, ...)."""
        row = plan * self.fields["qpos"].shape[1] + step
        return {n: torch.index_select(self.flat[n], 0, row) for n in names}
