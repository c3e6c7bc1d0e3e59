"""`validate` and `info` for dataset files (the CLI prints what these return).

`validate` re-checks a file from its stored arrays: schema and checksums, shapes and
finiteness, unit quaternions and normals, unilateral forces, inactive contacts carrying
no force, and the stored feasibility metrics against values recomputed from the arrays
(joint limits with the testbed's overrides, torque limits, friction cones with μ from the
registry's contact sequence, and the dynamics defect through a robot-model hook).
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from cwbp_gym.dataset import (
    DatasetMeta,
    Plan,
    iter_plans,
    read_failures,
    read_index,
    read_meta,
    sidecar_path,
    verify_checksum,
)
from cwbp_gym.errors import CwbpError, DatasetError
from cwbp_planner.build.jobs import load_callable
from cwbp_planner.stage3.tolerances import CONE_TOL

__all__ = ["DEFAULT_DYNAMICS_HOOK", "ValidationReport", "info_table", "recompute", "validate"]

#: `hook(plan, meta) -> float`: max dynamics defect recomputed with the robot model.
DEFAULT_DYNAMICS_HOOK = "cwbp_planner.pipeline:dynamics_defect"
DynamicsHook = Callable[[Plan, DatasetMeta], float]
TOL = 1e-6  # absolute tolerance of recomputed metrics and unit norms [m, rad, N, N m]
RTOL = 1e-3

#: Per phase of a sequence, {frame: (surface rotation (3, 3), μ)}.
Contacts = tuple[dict[str, tuple[np.ndarray, float]], ...]


@dataclass
class ValidationReport:
    path: Path
    problems: list[str] = field(default_factory=list)  # each makes the file invalid
    notes: list[str] = field(default_factory=list)  # checks skipped and why
    n_plans: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems


def recompute(plan: Plan, meta: DatasetMeta) -> dict[str, float]:
    """Metrics recomputable from the arrays alone; a key is absent when its data is."""
    lay, out = meta.layout, {}
    lim = _joint_limits(plan, meta)
    if lim is not None:
        qj = plan.q[:, 7:]
        out["joint_limit_violation"] = float(
            max(0.0, (qj - lim[:, 1]).max(), (lim[:, 0] - qj).max())
        )
    if lay.torque_limits is not None and plan.tau is not None:
        out["torque_limit_violation"] = float(
            max(0.0, (np.abs(plan.tau) - np.asarray(lay.torque_limits)).max())
        )
    cones = _sequence_contacts(plan)
    if cones is not None and plan.contact_forces is not None:
        out["friction_cone_violation"] = _cone_violation(plan, cones)
    return out


def _joint_limits(plan: Plan, meta: DatasetMeta) -> np.ndarray | None:
    """(nu, 2) position limits [rad] the plan was made with: the layout's, with its
    testbed's overrides (`Testbed.joint_limits`, e.g. the tilted stairs' ankle roll) from
    the registry. None without layout limits, or when the registry's testbed has overrides
    but is not the definition the plan was made on (its hash differs): the limits it was
    planned with are then unknown."""
    lay = meta.layout
    if lay.joint_position_limits is None:
        return None
    lim = np.array(lay.joint_position_limits, dtype=float)
    want = plan.spec.get("testbed_hash")
    known = _registry_joint_limits(plan.testbed)
    if known is None:  # not in the registry: the layout's limits
        return lim
    overrides, definition = known
    if overrides and want and want != definition:
        return None
    for name, (lo, hi) in overrides.items():
        if name in lay.joint_names:
            lim[lay.joint_names.index(name)] = lo, hi
    return lim


@lru_cache(maxsize=16)
def _registry_joint_limits(testbed: str) -> tuple[dict[str, tuple[float, float]], str] | None:
    """The registry testbed's joint-limit overrides {joint: (lo, hi)} [rad] and its
    definition hash, or None when the registry has no such testbed."""
    from cwbp_gym.registry import load_testbed

    try:
        tb = load_testbed(testbed)
    except CwbpError:
        return None
    return dict(tb.joint_limits), tb.definition_hash


def _sequence_contacts(plan: Plan) -> Contacts | None:
    """Per phase, {frame: (surface rotation (3, 3), μ)} of the plan's contact sequence as
    the registry defines it (μ from the testbed's surfaces), or None when the registry's
    sequence is not the one the plan was made from (its definition hash differs)."""
    if not plan.spec:
        return None
    return _registry_contacts(plan.sequence, plan.spec.get("sequence_hash"))


@lru_cache(maxsize=64)
def _registry_contacts(sequence: str, sequence_hash: str | None) -> Contacts | None:
    """`_sequence_contacts` per (sequence, definition hash): a dataset's plans share a few
    sequences, whose files are read once."""
    from cwbp_gym.registry import load_sequence

    try:
        seq = load_sequence(sequence)
    except CwbpError:
        return None
    if sequence_hash != seq.definition_hash:
        return None
    return tuple(
        {c.frame: (np.asarray(c.rotation), float(c.friction)) for c in ph.contacts}
        for ph in seq.phases
    )


def _cone_violation(plan: Plan, cones: Contacts) -> float:
    """The largest contact-cone violation [N or N m] of the stored forces, by the
    independent check's cone test (Coulomb cones, the feet's centre of pressure)."""
    from cwbp_gym.robot import FOOT_FRAMES
    from cwbp_planner.stage3.feasibility import cone_violation

    worst = 0.0
    for k, phase in enumerate(plan.phase_index[:-1]):
        for frame, (rotation, mu) in cones[int(phase)].items():
            wrench = np.zeros(6)
            f = plan.contact_forces[frame][k]
            wrench[: len(f)] = f
            worst = max(worst, cone_violation(wrench, rotation, mu, frame in FOOT_FRAMES))
    return worst


def _physics(plan: Plan, meta: DatasetMeta) -> list[str]:
    bad = []
    qn = np.linalg.norm(plan.q[:, 3:7], axis=1)
    if np.abs(qn - 1).max() > TOL:
        bad.append(f"base quaternion norm off by {np.abs(qn - 1).max():.2e}")
    act = plan.active_contacts
    nn = np.linalg.norm(plan.contact_normals, axis=2)
    if np.abs(nn[act] - 1).max(initial=0) > TOL or np.abs(nn[~act]).max(initial=0) > 0:
        bad.append("contact normals not unit where active or not zero where inactive")
    # Force checks hold plans to their verdict: a plan stored as infeasible may violate
    # them (its reason says how); one stored as feasible may not.
    if plan.contact_forces is not None and plan.feasibility.feasible:
        knot_act = act[plan.phase_index[:-1]]  # (T-1, n_ee)
        for j, ee in enumerate(meta.layout.end_effectors):
            f = plan.contact_forces[ee]
            if np.abs(f[~knot_act[:, j]]).max(initial=0) > TOL:
                bad.append(f"{ee} carries force while not in contact")
            n = plan.contact_normals[plan.phase_index[:-1], j]
            # Feasible means inside the cone up to CONE_TOL (the barrier is soft).
            if np.einsum("ij,ij->i", f[:, :3], n).min(initial=0) < -CONE_TOL:
                bad.append(f"{ee} pulls on its surface (normal force < -{CONE_TOL} N)")
    return bad


def _hook(path: str | None, report: ValidationReport) -> DynamicsHook | None:
    try:
        return load_callable(path or DEFAULT_DYNAMICS_HOOK)
    except CwbpError:
        if path:
            raise
        report.notes.append(
            f"dynamics defect not recomputed: the robot-model hook "
            f"{DEFAULT_DYNAMICS_HOOK} is not available; pass --dynamics-hook "
            "MODULE:FUNC"
        )
        return None


def validate(path: str | Path, *, dynamics_hook: str | None = None) -> ValidationReport:
    """Every check in the module doc; file-level faults become one problem line."""
    report = ValidationReport(Path(path))
    try:
        meta = read_meta(path)
        if sidecar_path(Path(path)).exists():
            verify_checksum(Path(path))
        else:
            report.problems.append(f"no checksum sidecar {sidecar_path(Path(path)).name}")
        hook = _hook(dynamics_hook, report)
        for plan in iter_plans(path):
            report.n_plans += 1
            if _joint_limits(plan, meta) is None and meta.layout.joint_position_limits:
                report.notes.append(
                    f"plan {plan.job_id}: joint limits not rechecked: the registry's "
                    f"testbed {plan.testbed!r} is not the one it was planned on"
                )
            if plan.contact_forces is not None and _sequence_contacts(plan) is None:
                report.notes.append(
                    f"plan {plan.job_id}: friction cones not rechecked: the registry's "
                    f"sequence {plan.sequence!r} is not the one it was planned with"
                )
            report.problems += [f"plan {plan.job_id}: {m}" for m in _check(plan, meta, hook)]
    except DatasetError as exc:
        report.problems.append(str(exc))
    return report


def _check(plan: Plan, meta: DatasetMeta, hook: DynamicsHook | None) -> list[str]:
    bad = _physics(plan, meta)
    metrics = recompute(plan, meta)
    if hook is not None and plan.plan_kind == "dynamic":
        metrics["dynamics_defect"] = float(hook(plan, meta))
    for name, value in metrics.items():
        stored = getattr(plan.feasibility, name)
        if not np.isnan(stored) and abs(value - stored) > max(TOL, RTOL * abs(stored)):
            bad.append(f"{name} stored {stored:.4g}, recomputed {value:.4g}")
    return bad


def info_table(path: str | Path) -> str:
    """Header and a table: plans, feasible, failures, mean (std) solve time per sequence."""
    meta, index = read_meta(path), read_index(path)
    fails: dict[tuple[str, str], int] = defaultdict(int)
    for rec in read_failures(path):
        spec = json.loads(rec["job_spec"])
        fails[spec["testbed"], spec["sequence"]] += 1
    lines = [
        f"{path}: {meta.name} (schema {meta.schema_version}, created {meta.created}, "
        f"cwbp {meta.package_version} @ {meta.git_revision[:12]})",
        f"robot model {meta.robot_model_hash[:16]}, {len(index)} plans, "
        f"{sum(fails.values())} failed jobs",
        "",
    ]
    head = ("testbed", "sequence", "plans", "feasible", "failed", "kinds", "solve [s]")
    rows = []
    keys = sorted({(str(r["testbed"]), str(r["sequence"])) for r in index} | set(fails))
    for tb, seq in keys:
        sel = index[(index["testbed"] == tb) & (index["sequence"] == seq)]
        t = sel["solve_time"]
        rows.append(
            (
                tb,
                seq,
                str(len(sel)),
                f"{int(sel['feasible'].sum())}/{len(sel)}",
                str(fails[tb, seq]),
                ",".join(sorted(set(sel["plan_kind"]))) or "-",
                f"{t.mean():.1f} ({t.std():.1f})" if len(sel) else "-",
            )
        )
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines += [fmt.format(*head), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*r) for r in rows]
    return "\n".join(lines)
