"""Job specs for `build-dataset`: what one planner run gets, how specs are enumerated, and
how a planner plugs in.

A job spec is a pure value. Its canonical JSON hashes to `spec_hash`; the job id
(`spec_hash[:16]`) and the planner's seed come from that hash, so results do not depend
on which executor, worker or order ran them: every planner process runs the same solver
threads (`cwbp_planner.threads`: one, unless ``CWBP_SOLVER_THREADS`` says otherwise; another
thread count takes another floating-point path, and a plan can end elsewhere). A CSQP call
that reaches its wall-clock cap (`Stage3Config.max_solve_time`) makes the plan depend on
the machine's load as well.

A planner plugs in as a module with two functions, named by import path
(``package.module:run_job`` or ``/path/to/file.py:run_job``)::

    def run_job(spec: JobSpec) -> cwbp_gym.dataset.Plan: ...    # deterministic in spec
    def describe_planner() -> PlannerDescription: ...            # layout, robot hash, config

A spec may name a plan to start from (`JobSpec.warm_start`, set by `assign_warm_starts`
for ``build-dataset --warm-start``); what a planner makes of it is its own.

`run_job` returns a Plan (feasible or not, with its verdict); the driver stamps the spec's
provenance (job id, hashes, testbed, ...) onto it. Raising `PlanInfeasible` or any other
exception records the job as failed without a plan.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import importlib
import importlib.util
import json
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cwbp_gym.dataset import Plan, RobotLayout, load_dataset
from cwbp_gym.errors import CwbpError, RegistryError

__all__ = [
    "DEFAULT_JOB_FN",
    "JobSpec",
    "PlannerDescription",
    "Target",
    "apply_settings",
    "describe_job_module",
    "expand_jobs",
    "load_callable",
    "registry_targets",
    "resolve_targets",
    "stamp",
]

#: The real planner; `cwbp_planner.pipeline` provides `run_job` and `describe_planner`.
DEFAULT_JOB_FN = "cwbp_planner.pipeline:run_job"
_XY_DECIMALS = 4  # initial positions are rounded to 0.1 mm so specs read well and hash stably


@dataclass(frozen=True, kw_only=True)
class Target:
    """One contact sequence of one testbed to plan, with its spawn domain."""

    testbed: str
    sequence: str
    knee_styles: tuple[str, ...]  # knee modalities to plan with
    # ((x_lo, x_hi), (y_lo, y_hi)) [m] box the initial base x, y is drawn from
    spawn_domain: tuple[tuple[float, float], tuple[float, float]]
    testbed_hash: str  # sha256 of the testbed definition
    sequence_hash: str  # sha256 of the sequence definition

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Target:
        (x0, x1), (y0, y1) = d["spawn_domain"]
        return cls(
            testbed=str(d["testbed"]),
            sequence=str(d["sequence"]),
            knee_styles=tuple(d["knee_styles"]),
            spawn_domain=((float(x0), float(x1)), (float(y0), float(y1))),
            testbed_hash=str(d["testbed_hash"]),
            sequence_hash=str(d["sequence_hash"]),
        )


@dataclass(frozen=True, kw_only=True)
class JobSpec:
    """Everything one planner run depends on."""

    testbed: str
    sequence: str
    knee_style: str
    trial: int  # 0-based index of the sampled initial position
    initial_base_xy: tuple[float, float]  # [m]
    planner_config: str  # canonical JSON of the planner configuration
    testbed_hash: str
    sequence_hash: str
    #: The plans this job may start from, ``DATASET#JOB_ID[,JOB_ID...]`` (a registry
    #: name or a path, then plans of it, tried in that order), or "" to plan from
    #: scratch. Left out of the JSON when "", so a job from scratch keeps its id.
    warm_start: str = ""
    #: Plan only from ``warm_start``: a plan it leaves infeasible is stored as it is, not
    #: planned from scratch as well (what the warm start alone achieves, in its time).
    #: Left out of the JSON when False, like ``warm_start``.
    warm_only: bool = False

    def __post_init__(self) -> None:
        if self.warm_only and not self.warm_start:
            raise CwbpError(
                f"job {self.testbed}/{self.sequence} trial {self.trial}: warm_only "
                "without a warm_start"
            )

    def to_json(self) -> str:
        """Canonical JSON: sorted keys, no whitespace; floats round-trip exactly."""
        d = dataclasses.asdict(self)
        for key in ("warm_start", "warm_only"):
            if not d[key]:
                del d[key]
        d["initial_base_xy"] = list(self.initial_base_xy)
        d["planner_config"] = json.loads(self.planner_config)
        return json.dumps(d, sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> JobSpec:
        d = json.loads(text)
        d["initial_base_xy"] = tuple(d["initial_base_xy"])
        d["planner_config"] = canonical_json(d["planner_config"])
        return cls(**d)

    @property
    def spec_hash(self) -> str:
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    @property
    def job_id(self) -> str:
        return self.spec_hash[:16]

    @property
    def seed(self) -> int:
        """Planner RNG seed in [0, 2**63), from the spec hash."""
        return int(self.spec_hash[16:32], 16) & (2**63 - 1)


@dataclass(frozen=True, kw_only=True)
class PlannerDescription:
    """What a job module tells the driver before any job runs."""

    layout: RobotLayout
    robot_model_hash: str
    planner_config: Mapping[str, Any]  # JSON-serialisable; part of every job spec
    #: testbed -> {dotted key: value} over ``planner_config`` for that testbed's jobs
    #: (`apply_settings`): settings a testbed needs that the others do not.
    testbed_settings: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)

    def config_for(self, testbed: str) -> dict[str, Any]:
        """The planner configuration of ``testbed``'s jobs: ``planner_config`` with that
        testbed's settings."""
        settings = self.testbed_settings.get(testbed, {})
        return apply_settings(self.planner_config, settings, f"testbed {testbed!r}: ")


def override_config(config: Mapping[str, Any], assignments: Sequence[str]) -> dict[str, Any]:
    """``config`` (a planner's JSON configuration) with ``assignments`` applied, each
    ``"dotted.key=value"`` (``stage3.max_qp_iters=300``; the value as JSON, else as a
    string), as `apply_settings` (whose errors name the assignment)."""
    out = json.loads(json.dumps(config))
    for item in assignments:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise CwbpError(f"--set {item!r}: expected KEY=VALUE, e.g. stage3.max_qp_iters=300")
        try:
            value = json.loads(text)
        except ValueError:
            value = text
        out = apply_settings(out, {key: value}, f"--set {item!r}: ")
    return out


def job_configs(
    desc: PlannerDescription, targets: Iterable[Target], assignments: Sequence[str]
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The planner configurations ``build-dataset`` gives its jobs: ``desc``'s with
    ``assignments`` (``--set``) over it, and per testbed of ``targets`` that has its own
    settings, its configuration (`PlannerDescription.config_for`) with ``assignments``
    over that. Returns ``(default, {testbed: config})``."""
    own = {
        t.testbed: override_config(desc.config_for(t.testbed), assignments)
        for t in targets
        if t.testbed in desc.testbed_settings
    }
    return override_config(desc.planner_config, assignments), own


def apply_settings(
    config: Mapping[str, Any], settings: Mapping[str, Any], where: str = ""
) -> dict[str, Any]:
    """A copy of ``config`` (a planner's JSON configuration) with ``settings``, {dotted
    key: value} (``{"stage3.max_qp_iters": 300}``), written over it. A key the
    configuration does not have, or a value of another JSON type than the one it replaces
    (an int for a float is fine), is a `CwbpError` naming it after ``where``."""
    out = json.loads(json.dumps(config))
    for key, value in settings.items():
        *path, last = key.split(".")
        node = out
        for i, part in enumerate(path):
            node = node.get(part) if isinstance(node, dict) else None
            if not isinstance(node, dict):
                raise CwbpError(f"{where}no section {'.'.join(path[: i + 1])!r}")
        if last not in node:
            close = difflib.get_close_matches(last, sorted(node), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise CwbpError(f"{where}the planner configuration has no {key!r}{hint}")
        old = node[last]
        numbers = isinstance(old, int | float) and isinstance(value, int | float)
        bools = isinstance(old, bool) == isinstance(value, bool)
        same = old is None or (bools and (numbers or type(old) is type(value)))
        if not same:
            raise CwbpError(
                f"{where}{key} is {type(old).__name__} ({old!r}), got {type(value).__name__}"
            )
        node[last] = json.loads(json.dumps(value))
    return out


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def _unit(*key: object) -> float:
    """A uniform number in [0, 1) from a hash of `key` (no RNG-version dependence)."""
    digest = hashlib.sha256(json.dumps(key).encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2**64


def expand_jobs(
    targets: Iterable[Target],
    *,
    trials: int,
    planner_config: Mapping[str, Any],
    sample_seed: int = 0,
    knee_mode: str = "product",
    testbed_configs: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[JobSpec]:
    """testbed x sequence x knee style x `trials` initial positions -> job specs, each
    with `planner_config`, or its testbed's entry of `testbed_configs`.

    Initial (x, y) are uniform in the target's spawn domain, seeded by (sample_seed,
    testbed, sequence, trial): every knee style of a trial starts at the same place.
    `knee_mode` "product" plans every knee style per position; "random" assigns one
    per position (the paper's protocol), chosen by the same hash.
    """
    if trials < 1:
        raise CwbpError(f"trials must be >= 1, got {trials}")
    if knee_mode not in ("product", "random"):
        raise CwbpError(f"knee_mode must be 'product' or 'random', got {knee_mode!r}")
    default = canonical_json(planner_config)
    own = {tb: canonical_json(c) for tb, c in (testbed_configs or {}).items()}
    specs = []
    for tg in targets:
        cfg = own.get(tg.testbed, default)
        (x0, x1), (y0, y1) = tg.spawn_domain
        for trial in range(trials):
            key = (sample_seed, tg.testbed, tg.sequence, trial)
            xy = (
                round(x0 + (x1 - x0) * _unit(*key, "x"), _XY_DECIMALS),
                round(y0 + (y1 - y0) * _unit(*key, "y"), _XY_DECIMALS),
            )
            styles = tg.knee_styles
            if knee_mode == "random":
                styles = (styles[int(_unit(*key, "knee") * len(styles))],)
            specs.extend(
                JobSpec(
                    testbed=tg.testbed,
                    sequence=tg.sequence,
                    knee_style=k,
                    trial=trial,
                    initial_base_xy=xy,
                    planner_config=cfg,
                    testbed_hash=tg.testbed_hash,
                    sequence_hash=tg.sequence_hash,
                )
                for k in styles
            )
    ids = [s.job_id for s in specs]
    if len(set(ids)) != len(ids):
        raise CwbpError("duplicate job specs: targets list a testbed/sequence/knee style twice")
    return specs


def warm_start_ref(dataset: str | os.PathLike[str], job_ids: str | Sequence[str]) -> str:
    """The `JobSpec.warm_start` of plan ``job_ids`` of ``dataset`` (one id, or several,
    closest first: ``DATASET#ID1,ID2``; a registry name, or a path, which is made absolute
    so that any worker finds it)."""
    text = os.fspath(dataset)
    if Path(text).is_file():
        text = str(Path(text).resolve())
    ids = [job_ids] if isinstance(job_ids, str) else list(job_ids)
    return f"{text}#{','.join(ids)}"


def split_warm_start(ref: str) -> tuple[str, tuple[str, ...]]:
    """``(dataset, job_ids)`` of a `JobSpec.warm_start`; `CwbpError` if it is not one."""
    dataset, sep, tail = ref.rpartition("#")
    ids = tuple(tail.split(",")) if tail else ()
    if not sep or not ids or not all(ids):
        raise CwbpError(f"warm start {ref!r}: expected DATASET#JOB_ID[,JOB_ID...]")
    if not dataset:
        raise CwbpError(f"warm start {ref!r} names no dataset to load plans {tail} from")
    return dataset, ids


#: Source plans a warm-started job may start from, tried closest first until one ends
#: feasible (`stage3.warm_start.solve_warm`). Two: on the five failures of the v12
#: leave-one-out (each from its closest source), the second-closest source gave a feasible
#: plan in three (28-71 s) and failed in two (118 and 528 s) (`docs/benchmark/warm_start.md`);
#: each try that fails costs up to a polish's caps (~500-770 s on the stairs).
WARM_CANDIDATES = 2


def assign_warm_starts(
    specs: Sequence[JobSpec],
    dataset: str | os.PathLike[str],
    *,
    warm_only: bool = False,
    candidates: int = WARM_CANDIDATES,
) -> list[JobSpec]:
    """``specs``, each to start from one of the ``candidates`` closest (initial base x, y)
    feasible plans of ``dataset`` of its testbed, sequence and knee style at other spawns
    (more than 1 mm away: a plan is never its own start), closest first, with
    `JobSpec.warm_only` set to ``warm_only``. `CwbpError` naming the job when there is
    none."""
    if candidates < 1:
        raise CwbpError(f"warm start from {os.fspath(dataset)}: candidates must be >= 1")
    plans = load_dataset(dataset).plans
    out = []
    for spec in specs:
        xy = np.asarray(spec.initial_base_xy, float)
        pool = [
            p
            for p in plans
            if (p.testbed, p.sequence, p.knee_style)
            == (spec.testbed, spec.sequence, spec.knee_style)
            and p.tau is not None
            and np.linalg.norm(p.initial_base_xy - xy) > 1e-3
        ]
        if not pool:
            raise CwbpError(
                f"warm start from {os.fspath(dataset)}: no feasible dynamic plan of "
                f"{spec.testbed}/{spec.sequence} ({spec.knee_style} knees) at another spawn "
                f"for job {spec.job_id}"
            )
        pool.sort(key=lambda p: float(np.linalg.norm(p.initial_base_xy - xy)))
        ref = warm_start_ref(dataset, [p.job_id for p in pool[:candidates]])
        out.append(dataclasses.replace(spec, warm_start=ref, warm_only=warm_only))
    return out


def reassign_warm_start(
    spec: JobSpec, *, candidates: int = WARM_CANDIDATES, warm_only: bool | None = None
) -> JobSpec:
    """A warm-started ``spec`` with its sources assigned again from the same dataset
    (`assign_warm_starts`: the ``candidates`` closest), ``warm_only`` as given or as the
    spec had it: the job with more or fewer sources."""
    dataset, _ = split_warm_start(spec.warm_start)
    bare = dataclasses.replace(spec, warm_start="", warm_only=False)
    only = spec.warm_only if warm_only is None else warm_only
    return assign_warm_starts([bare], dataset, warm_only=only, candidates=candidates)[0]


def stamp(plan: Plan, spec: JobSpec) -> Plan:
    """`plan` with the spec's provenance fields written over whatever the job put there."""
    return dataclasses.replace(
        plan,
        job_id=spec.job_id,
        spec_hash=spec.spec_hash,
        job_spec=spec.to_json(),
        testbed=spec.testbed,
        sequence=spec.sequence,
        knee_style=spec.knee_style,
        initial_base_xy=np.asarray(spec.initial_base_xy, dtype=float),
        seed=spec.seed,
    )


def _import_module(ref: str) -> Any:
    if ref.endswith(".py"):
        path = Path(ref).resolve()
        name = f"_cwbp_job_{hashlib.sha256(str(path).encode()).hexdigest()[:12]}"
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None or not path.is_file():
            raise ImportError(f"no Python file {path}")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return importlib.import_module(ref)


def load_callable(path: str) -> Callable[..., Any]:
    """``module:attr`` or ``file.py:attr`` -> the callable; CwbpError says what is missing."""
    module_ref, _, attr = path.rpartition(":")
    if not module_ref or not attr:
        raise CwbpError(f"job function {path!r} must look like 'package.module:function'")
    try:
        module = _import_module(module_ref)
    except ImportError as exc:
        hint = (
            " (the planner pipeline has not been written yet; pass --job-fn)"
            if module_ref == DEFAULT_JOB_FN.partition(":")[0]
            else ""
        )
        raise CwbpError(f"cannot import job module {module_ref!r}: {exc}{hint}") from None
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise CwbpError(f"{module_ref!r} has no function {attr!r}")
    return fn


def describe_job_module(job_fn: str) -> PlannerDescription:
    """Call ``describe_planner()`` of the module holding `job_fn`."""
    module_ref = job_fn.rpartition(":")[0]
    desc = load_callable(f"{module_ref}:describe_planner")()
    if not isinstance(desc, PlannerDescription):
        raise CwbpError(f"{module_ref}:describe_planner() must return a PlannerDescription")
    return desc


def specs_by_id(specs: Sequence[JobSpec]) -> dict[str, JobSpec]:
    return {s.job_id: s for s in specs}


def registry_targets(
    knee_styles: str = "default", *, testbeds: Sequence[str] | None = None
) -> list[Target]:
    """Every testbed x sequence of the testbed registry (of ``testbeds`` only, if given), as
    build targets.

    The one place `build-dataset` meets the registry loader (`cwbp_gym.registry`).
    ``knee_styles``: "default" plans each sequence's default knee style, "all" every
    style the sequence offers. With ``testbeds``, only their sequences are loaded: a
    broken file elsewhere is skipped with a warning; without, every file must load.
    """
    from cwbp_gym.registry import (
        definition_hash,
        list_sequences,
        list_testbeds,
        load_sequence,
        load_testbed,
    )

    if testbeds is None:
        names = list_sequences()
    else:
        known = list_testbeds()
        unknown = [t for t in testbeds if t not in known]
        if unknown:
            raise RegistryError(f"unknown testbed(s) {unknown}; valid: {known}")
        by_testbed = {t: list_sequences(t) for t in dict.fromkeys(testbeds)}
        empty = [t for t, seqs in by_testbed.items() if not seqs]
        if empty:
            raise RegistryError(f"no contact sequence names testbed(s) {empty}")
        names = sorted(n for seqs in by_testbed.values() for n in seqs)
    targets = []
    for name in names:
        try:
            seq = load_sequence(name)
        except RegistryError as exc:
            hint = "" if testbeds else " (pass --testbeds to plan only the other testbeds)"
            raise RegistryError(f"{exc}{hint}") from None
        tb = load_testbed(seq.testbed)
        styles = tuple(sorted(seq.knee_styles)) if knee_styles == "all" else (seq.knee_style,)
        targets.append(Target(
            testbed=tb.name, sequence=seq.name, knee_styles=styles,
            spawn_domain=(tuple(tb.spawn.x), tuple(tb.spawn.y)),
            testbed_hash=definition_hash("testbed", tb.name),
            sequence_hash=definition_hash("sequence", seq.name),
        ))  # fmt: skip
    return targets


def resolve_targets(testbeds: Sequence[str] | None, targets_file: Path | None) -> list[Target]:
    """Targets from `targets_file` (JSON list) or the registry (`registry_targets`), kept to
    `testbeds` if given."""
    if targets_file is None:
        return registry_targets(testbeds=testbeds or None)
    try:
        targets = [Target.from_dict(d) for d in json.loads(targets_file.read_text())]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CwbpError(f"{targets_file}: not a valid targets file ({exc!r})") from None
    if testbeds:
        known = sorted({t.testbed for t in targets})
        unknown = [t for t in testbeds if t not in known]
        if unknown:
            raise CwbpError(f"unknown testbed(s) {unknown}; known: {known}")
        targets = [t for t in targets if t.testbed in testbeds]
    return targets
