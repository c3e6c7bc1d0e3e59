"""Minari dataset (HDF5 storage), one episode per plan, at the plan's knots.

Episode i holds plan i of the selection: T observations at the knots t_0..t_{T-1} and
T − 1 actions, the joint torques held on [t_k, t_{k+1}) as the dataset defines them. An
observation is a Dict of the state and the contact schedule at the knot (MuJoCo
conventions, float64; `observation_space`):

=====================  ======================  =============================================
key                    space                   value at knot k
=====================  ======================  =============================================
``time``               Box (1,)                [s] t_k
``qpos``               Box (nq,)               MuJoCo qpos: base [m], quaternion (w, x, y, z),
                                               joints [rad] in the layout's joint order
``qvel``               Box (nv,)               MuJoCo qvel: base linear velocity [m/s] in the
                                               world frame, angular [rad/s] in the base frame,
                                               joints [rad/s]
``com``                Box (3,)                [m] centre of mass, world
``phase``              Box () int16            contact phase index
``active_contacts``    MultiBinary (n_ee,)     end effector in contact (layout order)
``contact_normals``    Box (n_ee, 3)           unit world surface normals, zeros if inactive
``contact_forces``     Dict ee -> Box (6,|3,)  [N, N m] planned world-aligned wrench on
                                               [t_k, t_{k+1}); the last knot repeats the last
                                               interval's, as the envs' reference does
=====================  ======================  =============================================

Rewards are 0 (a plan has none), terminations False, truncations True at the last step (the
plan ends; no terminal state). ``kinematic-guide-ik`` plans, which have no torques, are
refused. The plan's provenance and verdict are the episode's
``options``; the source file, robot layout and conventions are in the dataset's
``description`` and its ``cwbp`` metadata entry. The dataset id is ``cwbp/<NAME-vN>``, the
output folder's name; `minari.load_dataset` finds it when the folder is
``$MINARI_DATASETS_PATH/cwbp/NAME-vN``, and ``minari.MinariDataset("<folder>/data")`` opens
it anywhere.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from cwbp_gym.dataset import DatasetMeta, Plan
from cwbp_gym.errors import MissingDependencyError
from cwbp_gym.robot.state import pin_to_mj_qpos, pin_to_mj_qvel

if TYPE_CHECKING:
    from tqdm import tqdm

    from cwbp_planner.export import Selection

__all__ = [
    "MINARI_NAMESPACE",
    "check_out",
    "episode_options",
    "minari_id",
    "observation_space",
    "plan_observations",
    "write",
]

MINARI_NAMESPACE = "cwbp"


def _minari() -> Any:
    try:
        import minari
    except ImportError as exc:
        raise MissingDependencyError(
            f"the Minari export needs the `minari` extra: pip install 'cwbp[minari]' ({exc})"
        ) from None
    return minari


def minari_id(out: Path) -> str:
    """The Minari dataset id of an export to folder ``out``: ``cwbp/<out.name>``."""
    from cwbp_planner.export import ExportError

    _minari()
    from minari.dataset.minari_dataset import parse_dataset_id

    dataset_id = f"{MINARI_NAMESPACE}/{out.name}"
    try:
        parse_dataset_id(dataset_id)  # TypeError when the version is missing
    except (ValueError, TypeError):
        raise ExportError(
            f"--out {out}: a Minari dataset folder is named NAME-vN (its id is "
            f"{MINARI_NAMESPACE}/NAME-vN), e.g. {out.parent / 'g1-v0'}"
        ) from None
    return dataset_id


def check_out(out: Path) -> None:
    """Minari is installed and ``out``'s name makes a dataset id."""
    minari_id(out)


def observation_space(meta: DatasetMeta) -> gym.spaces.Dict:
    """The observation space of every episode (module docstring)."""
    lay = meta.layout
    n_ee = len(lay.end_effectors)

    def box(*shape: int, low: float = -np.inf, high: float = np.inf) -> gym.spaces.Box:
        return gym.spaces.Box(low, high, shape, dtype=np.float64)

    return gym.spaces.Dict(
        {
            "time": box(1, low=0.0),
            "qpos": box(lay.nq),
            "qvel": box(lay.nv),
            "com": box(3),
            "phase": gym.spaces.Box(0, np.iinfo(np.int16).max, (), dtype=np.int16),
            "active_contacts": gym.spaces.MultiBinary(n_ee),
            "contact_normals": box(n_ee, 3, low=-1.0, high=1.0),
            "contact_forces": gym.spaces.Dict(
                {ee: box(d) for ee, d in zip(lay.end_effectors, lay.contact_dims, strict=True)}
            ),
        }
    )


def plan_observations(plan: Plan, meta: DatasetMeta) -> dict[str, Any]:
    """The T observations of a dynamic ``plan`` (one with contact forces): arrays with a
    leading knot axis (module docstring)."""
    if plan.contact_forces is None:
        raise ValueError(f"plan {plan.job_id} ({plan.plan_kind}) has no contact forces")
    held = np.minimum(np.arange(plan.n_knots), plan.n_knots - 2)  # knot -> its interval
    phase = plan.phase_index.astype(np.int16)
    forces = {ee: plan.contact_forces[ee][held] for ee in meta.layout.end_effectors}
    return {
        "time": plan.t[:, None].copy(),
        "qpos": np.stack([pin_to_mj_qpos(q) for q in plan.q]),
        "qvel": np.stack([pin_to_mj_qvel(q, v) for q, v in zip(plan.q, plan.v, strict=True)]),
        "com": plan.com.copy(),
        "phase": phase,
        "active_contacts": plan.active_contacts[phase].astype(np.int8),
        "contact_normals": plan.contact_normals[phase],
        "contact_forces": forces,
    }


def episode_options(plan: Plan) -> dict[str, Any]:
    """The plan's provenance and verdict (HDF5-attribute types), stored as episode options."""
    f = plan.feasibility
    return {
        "job_id": plan.job_id,
        "spec_hash": plan.spec_hash,
        "job_spec": plan.job_spec,
        "testbed": plan.testbed,
        "sequence": plan.sequence,
        "knee_style": plan.knee_style,
        "plan_kind": plan.plan_kind,
        "initial_base_xy": np.asarray(plan.initial_base_xy, dtype=np.float64),
        "planner_seed": int(plan.seed),
        "feasible": bool(f.feasible),
        "infeasible_reason": f.reason,
        "dynamics_defect": f.dynamics_defect,
        "max_penetration": f.max_penetration,
        "joint_limit_violation": f.joint_limit_violation,
        "torque_limit_violation": f.torque_limit_violation,
        "friction_cone_violation": f.friction_cone_violation,
        "duration": plan.duration,
    }


def _description(selection: Selection) -> str:
    meta, src = selection.meta, selection.source
    which = "feasible plans" if selection.feasible_only else "plans (feasible and infeasible)"
    return (
        f"Whole-body reference plans of the Unitree G1 in confined spaces, exported by cwbp "
        f"from dataset {meta.name} ({src.path.name}, sha256 {src.sha256 or 'not verified'}): "
        f"{len(selection.job_ids)} {which}, one episode per plan at its knots. Observations: "
        "MuJoCo qpos (base quaternion w, x, y, z) and qvel (base linear velocity in the world "
        "frame), CoM, contact phase, active contacts, normals and planned contact wrenches; "
        "actions: joint torques [N m] held on each knot interval; rewards 0. Plan provenance "
        "in each episode's options; field contract in cwbp's docs/export.md."
    )


def write(selection: Selection, tmp: Path, out: Path, bar: tqdm) -> None:
    """Write the Minari dataset of ``selection`` into the folder ``tmp`` (``tmp/data``), to
    be renamed to ``out``; ``bar`` counts the plans written."""
    from cwbp_planner.export import ExportError

    minari = _minari()
    from minari.data_collector import EpisodeBuffer
    from minari.dataset.minari_storage import MinariStorage

    kinds = zip(selection.job_ids, selection.plan_kinds, strict=True)
    kinematic = [job for job, kind in kinds if kind == "kinematic-guide-ik"]
    if kinematic:
        raise ExportError(
            f"plans {', '.join(kinematic)} are kinematic-guide-ik plans, without the torques "
            "that are the Minari actions; export them as mjlab"
        )
    meta = selection.meta
    lay = meta.layout
    storage = MinariStorage.new(
        tmp / "data",
        observation_space=observation_space(meta),
        action_space=gym.spaces.Box(-np.inf, np.inf, (lay.nu,), dtype=np.float64),
        data_format="hdf5",
    )
    storage.update_metadata(
        {
            "dataset_id": minari_id(out),
            "minari_version": minari.__version__,
            "description": _description(selection),
            "algorithm_name": "cwbp-planner (Bezier guides, DCOL refinement, CSQP whole-body)",
            "code_permalink": f"cwbp {meta.package_version} at {meta.git_revision}",
            "cwbp": {
                "source": {
                    "name": meta.name,
                    "path": str(selection.source.path),
                    "sha256": selection.source.sha256,
                    "robot_model_hash": meta.robot_model_hash,
                },
                "feasible_only": selection.feasible_only,
                "joint_names": list(lay.joint_names),
                "end_effectors": list(lay.end_effectors),
                "torque_limits": None if lay.torque_limits is None else list(lay.torque_limits),
                "qpos_convention": "mujoco: base xyz [m], quaternion wxyz, joints [rad]",
                "qvel_convention": "mujoco: base linear world [m/s], angular base [rad/s]",
                "planner_config": json.loads(json.dumps(meta.planner_config)),
            },
        }
    )
    for i, plan in enumerate(selection.plans()):
        steps = plan.n_knots - 1
        storage.update_episodes(
            [
                EpisodeBuffer(
                    id=i,
                    options=episode_options(plan),
                    observations=plan_observations(plan, meta),
                    actions=plan.tau.copy(),
                    rewards=np.zeros(steps),
                    terminations=np.zeros(steps, dtype=bool),
                    truncations=np.arange(steps) == steps - 1,
                    infos={},
                )
            ]
        )
        bar.update(1)
