"""The pipeline's configuration and the configurations of Table I.

* ``full`` — Stages 1, 2, 3 (both Stage-3 passes);
* ``no-knee`` — "spline avoid env w/o knee": guides without knee frames;
* ``lin-interp`` — "linear frame interpolation": frames move on straight lines between
  their contact targets and goals (no Stages 1-2; `baselines.linear_guide`);
* ``no-stage2`` — "w/o Stage 2": Stage-1 guides go straight to Stage 3;
* ``no-dyn-pass`` — "w/o dyn pass in Stage 3": the collision pass starts from the seed.

Every configuration runs Stage 3 with the `Stage3Config` defaults (the shipped settings)
except where its ablation says otherwise, and polishes a nearly feasible plan.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from cwbp_gym.errors import CwbpError
from cwbp_planner.build.jobs import apply_settings
from cwbp_planner.guides.stage1 import GuideConfig
from cwbp_planner.stage3.config import Stage3Config


@dataclass(frozen=True, kw_only=True)
class PipelineConfig:
    """One configuration of the pipeline: its Table I name, Stage 1-2 and Stage-3
    settings, and whether the guides are the linear-interpolation baseline."""

    name: str = "full"
    guide: GuideConfig = field(default_factory=GuideConfig)
    stage3: Stage3Config = field(default_factory=Stage3Config)
    linear_interpolation: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready nested dict (tuples as lists); `from_dict` inverts it."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PipelineConfig:
        """The configuration a job spec carries; an unknown or misspelt key anywhere is a
        `CwbpError` naming it (and the closest valid key), never silently ignored."""
        return _build(cls, data, "planner_config")


PIPELINE_CONFIGS: dict[str, PipelineConfig] = {
    "full": PipelineConfig(),
    "no-knee": PipelineConfig(name="no-knee", guide=GuideConfig(use_knees=False)),
    "lin-interp": PipelineConfig(name="lin-interp", linear_interpolation=True),
    "no-stage2": PipelineConfig(name="no-stage2", guide=GuideConfig(stage2=False)),
    "no-dyn-pass": PipelineConfig(name="no-dyn-pass", stage3=Stage3Config(dynamic_pass=False)),
}


#: A testbed's own settings over every configuration's, as {dotted key of
#: `PipelineConfig.to_dict`: value}: `pipeline_config` applies them for that testbed, and
#: ``build-dataset`` writes them into its jobs' specs (``--set`` goes over them).
#:
#: TiltedStairs, 300 ADMM iterations per CSQP QP (50 elsewhere): with 50, pass 1 takes its
#: full steps while the largest gap jumps 3-220 between knots, in the arm joint velocities
#: where a palm holds a wall, and ends with gaps 1.8e3 (check defect 14); with 300 it ends
#: at gaps 2.6 (defect 6.7e-3), and 2 of the 8 stairs spawns of cwbp-g1-v8 plan feasible
#: (docs/benchmark/tilted_stairs.md). Not for the other testbeds: on hole_step_over pass 1
#: ended worse (gaps 270 against 19) and 4.4x slower.
TESTBED_SETTINGS: dict[str, dict[str, Any]] = {
    "TiltedStairs": {
        "stage3.max_qp_iters": 300,
        "stage3.max_qp_iters_pass2": 300,
        "stage3.polish_max_qp_iters": 300,
    },
}


def pipeline_config(name: str, testbed: str | None = None) -> PipelineConfig:
    """The Table I configuration ``name`` (see `PIPELINE_CONFIGS`), with ``testbed``'s own
    settings (`TESTBED_SETTINGS`) if given."""
    try:
        cfg = PIPELINE_CONFIGS[name]
    except KeyError:
        raise CwbpError(
            f"unknown pipeline config {name!r}; valid: {sorted(PIPELINE_CONFIGS)}"
        ) from None
    settings = TESTBED_SETTINGS.get(testbed or "")
    if not settings:
        return cfg
    where = f"TESTBED_SETTINGS[{testbed!r}]: "
    return PipelineConfig.from_dict(apply_settings(cfg.to_dict(), settings, where))


def _build(cls: type, data: Any, where: str) -> Any:
    """``cls`` (a dataclass) from its `dataclasses.asdict` JSON form, field by field."""
    if not isinstance(data, Mapping):
        raise CwbpError(f"{where}: expected a table of {cls.__name__} fields, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - fields)
    if unknown:
        close = difflib.get_close_matches(unknown[0], sorted(fields), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise CwbpError(f"{where}: unknown key {unknown[0]!r}{hint}; valid: {sorted(fields)}")
    kwargs = {k: _value(hints[k], v, f"{where}.{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise CwbpError(f"{where}: {exc}") from None


def _value(hint: Any, value: Any, where: str) -> Any:
    """A JSON value as the field type ``hint`` wants it (nested dataclasses, tuples)."""
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, where)
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        return _value(inner[0], value, where) if len(inner) == 1 else value
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    return value
