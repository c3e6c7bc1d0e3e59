"""The HDF5 layout of schema version 1 (see docs/dataset.md): plan groups, root attributes,
the index table. Only `writer`, `reader` and `merge` call this module; nothing else touches h5py.

Raw form: a plan group read into a plain dict {"attrs": {...}, "data": {path: ndarray}} so
that migrations (`reader.register_migration`) can rewrite old layouts before `plan_from_raw`.
"""

from __future__ import annotations

import json
from typing import Any

import h5py
import numpy as np

from cwbp_gym.dataset.meta import DatasetMeta, RobotLayout
from cwbp_gym.dataset.plan import Feasibility, FrameReference, Plan

__all__ = [
    "INDEX_DTYPE",
    "index_row",
    "meta_from_attrs",
    "plan_from_raw",
    "read_plan_raw",
    "write_meta",
    "write_plan",
]

#: HDF5 dataset filters: chunked along time, byte shuffle + gzip, Fletcher-32 per chunk.
FILTERS: dict[str, Any] = {
    "shuffle": True,
    "compression": "gzip",
    "compression_opts": 4,
    "fletcher32": True,
}
CHUNK_ROWS = 512  # knots per chunk along the time axis

#: One row per plan in ``/index``, in the order of ``/plans``.
INDEX_DTYPE = np.dtype(
    [
        ("job_id", "S16"),
        ("testbed", "S64"),
        ("sequence", "S64"),
        ("knee_style", "S64"),
        ("plan_kind", "S32"),
        ("initial_base_xy", "<f8", (2,)),
        ("seed", "<i8"),
        ("feasible", "?"),
        ("n_knots", "<i4"),
        ("duration", "<f8"),
        ("solve_time", "<f8"),
    ]
)
FEASIBILITY_FLOATS = (
    "dynamics_defect",
    "max_penetration",
    "joint_limit_violation",
    "torque_limit_violation",
    "friction_cone_violation",
)


def _dataset(group: h5py.Group, name: str, arr: np.ndarray) -> None:
    chunks = (min(max(arr.shape[0], 1), CHUNK_ROWS), *arr.shape[1:]) if arr.ndim else None
    group.create_dataset(name, data=arr, chunks=chunks, **FILTERS)


def write_meta(f: h5py.File, meta: DatasetMeta) -> None:
    """Root attributes (everything but `complete`, which the writer sets last)."""
    a = f.attrs
    a["schema_version"] = meta.schema_version
    a["name"] = meta.name
    a["created"] = meta.created
    a["package_version"] = meta.package_version
    a["git_revision"] = meta.git_revision
    a["robot_model_hash"] = meta.robot_model_hash
    a["robot_layout"] = meta.layout.to_json()
    a["planner_config"] = json.dumps(meta.planner_config, sort_keys=True)
    a["testbed_hashes"] = json.dumps(meta.testbed_hashes, sort_keys=True)
    a["sequence_hashes"] = json.dumps(meta.sequence_hashes, sort_keys=True)
    a["extra"] = json.dumps(meta.extra, sort_keys=True)


def meta_from_attrs(attrs: dict[str, Any]) -> DatasetMeta:
    """Inverse of `write_meta` on a dict of root attributes."""
    return DatasetMeta(
        name=str(attrs["name"]),
        layout=RobotLayout.from_json(attrs["robot_layout"]),
        robot_model_hash=str(attrs["robot_model_hash"]),
        planner_config=json.loads(attrs["planner_config"]),
        testbed_hashes=json.loads(attrs["testbed_hashes"]),
        sequence_hashes=json.loads(attrs["sequence_hashes"]),
        package_version=str(attrs["package_version"]),
        git_revision=str(attrs["git_revision"]),
        created=str(attrs["created"]),
        schema_version=int(attrs["schema_version"]),
        extra=json.loads(attrs["extra"]),
    )


def write_plan(plans: h5py.Group, plan: Plan) -> None:
    """Write `plan` as ``plans/<job_id>``; its `complete` attribute is written last."""
    g = plans.create_group(plan.job_id)
    for name in ("t", "q", "v", "com", "contact_normals"):
        _dataset(g, name, np.asarray(getattr(plan, name), dtype="<f8"))
    _dataset(g, "phase_index", np.asarray(plan.phase_index, dtype="<i2"))
    _dataset(g, "active_contacts", np.asarray(plan.active_contacts, dtype=bool))
    if plan.tau is not None:
        _dataset(g, "tau", np.asarray(plan.tau, dtype="<f8"))
    if plan.contact_forces is not None:
        fg = g.create_group("contact_forces")
        for ee, arr in plan.contact_forces.items():
            _dataset(fg, ee, np.asarray(arr, dtype="<f8"))
    rg = g.create_group("frame_refs")
    for frame, ref in plan.frame_refs.items():
        sub = rg.create_group(frame)
        _dataset(sub, "control_points", np.asarray(ref.control_points, dtype="<f8"))
        _dataset(sub, "segment_times", np.asarray(ref.segment_times, dtype="<f8"))
    a = g.attrs
    for name in (
        "job_id",
        "spec_hash",
        "job_spec",
        "testbed",
        "sequence",
        "knee_style",
        "plan_kind",
    ):
        a[name] = getattr(plan, name)
    a["initial_base_xy"] = np.asarray(plan.initial_base_xy, dtype="<f8")
    a["seed"] = np.int64(plan.seed)
    fz = plan.feasibility
    a["feasible"] = bool(fz.feasible)
    a["infeasible_reason"] = fz.reason
    for name in FEASIBILITY_FLOATS:
        a[name] = float(getattr(fz, name))
    for key in ("solve_times", "solver_iterations"):
        sub = g.create_group(key)
        for stage, value in getattr(plan, key).items():
            sub.attrs[stage] = float(value) if key == "solve_times" else np.int64(value)
    a["complete"] = True


def _read_tree(g: h5py.Group, prefix: str, out: dict[str, Any]) -> None:
    for name, item in g.items():
        path = f"{prefix}{name}"
        if isinstance(item, h5py.Dataset):
            out[path] = item[()]
        else:
            out[path + "/@attrs"] = {k: _py(v) for k, v in item.attrs.items()}
            _read_tree(item, path + "/", out)


def _py(v: Any) -> Any:
    """HDF5 attribute value -> plain Python / NumPy."""
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return v
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def read_plan_raw(g: h5py.Group) -> dict[str, Any]:
    """Every dataset and attribute of a plan group, fully read into memory."""
    data: dict[str, Any] = {}
    _read_tree(g, "", data)
    return {"attrs": {k: _py(v) for k, v in g.attrs.items()}, "data": data}


def plan_from_raw(raw: dict[str, Any]) -> Plan:
    """Build a `Plan` from the raw form of the current schema."""
    a, d = raw["attrs"], raw["data"]
    forces = None
    if "contact_forces/@attrs" in d:
        forces = {
            k.split("/", 1)[1]: v
            for k, v in d.items()
            if k.startswith("contact_forces/") and not k.endswith("@attrs")
        }
    frames = sorted(
        {k.split("/")[1] for k in d if k.startswith("frame_refs/") and k.count("/") == 2}
    )
    refs = {
        fr: FrameReference(
            control_points=d[f"frame_refs/{fr}/control_points"],
            segment_times=d[f"frame_refs/{fr}/segment_times"],
        )
        for fr in frames
    }
    feas = Feasibility(
        feasible=bool(a["feasible"]),
        reason=str(a["infeasible_reason"]),
        **{n: float(a[n]) for n in FEASIBILITY_FLOATS},
    )
    return Plan(
        job_id=a["job_id"],
        spec_hash=a["spec_hash"],
        job_spec=a["job_spec"],
        testbed=a["testbed"],
        sequence=a["sequence"],
        knee_style=a["knee_style"],
        initial_base_xy=np.asarray(a["initial_base_xy"], dtype=float),
        seed=int(a["seed"]),
        plan_kind=a["plan_kind"],
        t=d["t"],
        q=d["q"],
        v=d["v"],
        tau=d.get("tau"),
        com=d["com"],
        contact_forces=forces,
        phase_index=d["phase_index"],
        active_contacts=d["active_contacts"],
        contact_normals=d["contact_normals"],
        frame_refs=refs,
        feasibility=feas,
        solve_times={k: float(v) for k, v in d["solve_times/@attrs"].items()},
        solver_iterations={k: int(v) for k, v in d["solver_iterations/@attrs"].items()},
    )


def index_row(plan: Plan) -> tuple:
    """The `/index` row of `plan` (INDEX_DTYPE field order)."""
    return (
        plan.job_id.encode(),
        plan.testbed.encode(),
        plan.sequence.encode(),
        plan.knee_style.encode(),
        plan.plan_kind.encode(),
        np.asarray(plan.initial_base_xy, dtype=float),
        plan.seed,
        plan.feasibility.feasible,
        plan.n_knots,
        plan.duration,
        plan.total_solve_time,
    )
