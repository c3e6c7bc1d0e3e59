"""A deterministic stand-in for the planner: `run_job(spec)` synthesises a plan from the
spec's seed. Environment variables steer it for executor tests (workers inherit them):

CWBP_FAKE_SLEEP=S          sleep S seconds per job
CWBP_FAKE_DURATION, _RATE  plan length [s] and knot rate [Hz] (default 3 s at 20 Hz)
CWBP_FAKE_MARKERS=DIR      folder for "once" markers (first attempt misbehaves, later ones not)
CWBP_FAKE_CRASH=once:T | always:T   os._exit in trial T
CWBP_FAKE_HANG=once:T      sleep for an hour in trial T
CWBP_FAKE_RAISE=T          raise PlanInfeasible in trial T
CWBP_FAKE_ROBOT_HASH=H     robot model hash reported by describe_planner
CWBP_FAKE_STAIRS_SETTINGS=JSON  testbed_settings of TiltedStairs reported by describe_planner
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from cwbp_gym.dataset import Plan
from cwbp_gym.dataset.synthetic import synthetic_layout, synthetic_plan
from cwbp_gym.errors import PlanInfeasible
from cwbp_planner.build.jobs import JobSpec, PlannerDescription


def _cfg() -> tuple[float, float]:
    return (
        float(os.environ.get("CWBP_FAKE_DURATION", "3")),
        float(os.environ.get("CWBP_FAKE_RATE", "20")),
    )


def describe_planner() -> PlannerDescription:
    duration, rate = _cfg()
    stairs = os.environ.get("CWBP_FAKE_STAIRS_SETTINGS")
    return PlannerDescription(
        layout=synthetic_layout(),
        robot_model_hash=os.environ.get("CWBP_FAKE_ROBOT_HASH", "fake-robot"),
        planner_config={"fake": True, "duration_s": duration, "rate_hz": rate},
        testbed_settings={"TiltedStairs": json.loads(stairs)} if stairs else {},
    )


def _misbehave(name: str, spec: JobSpec) -> bool:
    rule = os.environ.get(name, "")
    if not rule:
        return False
    mode, _, trial = rule.partition(":")
    if int(trial) != spec.trial:
        return False
    if mode == "always":
        return True
    marker = Path(os.environ["CWBP_FAKE_MARKERS"]) / f"{name}-{spec.job_id}"
    if marker.exists():
        return False
    marker.touch()
    return True


def run_job(spec: JobSpec) -> Plan:
    time.sleep(float(os.environ.get("CWBP_FAKE_SLEEP", "0")))
    if _misbehave("CWBP_FAKE_CRASH", spec):
        os._exit(17)
    if _misbehave("CWBP_FAKE_HANG", spec):
        time.sleep(3600)
    if os.environ.get("CWBP_FAKE_RAISE") == str(spec.trial):
        raise PlanInfeasible("fake planner gives up", stage="stage3")
    # The spec's settings (describe_planner's, --set's and a testbed's own), else the
    # environment's for a spec made without them.
    duration, rate = _cfg()
    config = json.loads(spec.planner_config)
    duration, rate = config.get("duration_s", duration), config.get("rate_hz", rate)
    return synthetic_plan(
        seed=spec.seed,
        layout=synthetic_layout(),
        duration=duration,
        rate=rate,
        testbed=spec.testbed,
        sequence=spec.sequence,
        knee_style=spec.knee_style,
        initial_base_xy=spec.initial_base_xy,
        job_spec=spec.to_json(),
    )


# ---- shared by the test_build_* files (loaded by path: pytest runs in importlib mode) ----

FAKE_JOB = f"{Path(__file__).resolve()}:run_job"
TARGETS = [
    {
        "testbed": "Hole",
        "sequence": "step_over",
        "knee_styles": ["in", "out"],
        "spawn_domain": [[-1.0, -0.8], [-0.1, 0.1]],
        "testbed_hash": "1" * 64,
        "sequence_hash": "2" * 64,
    },
    {
        "testbed": "Hole",
        "sequence": "step_on",
        "knee_styles": ["in"],
        "spawn_domain": [[-1.0, -0.8], [-0.1, 0.1]],
        "testbed_hash": "1" * 64,
        "sequence_hash": "3" * 64,
    },
    {
        "testbed": "TiltedStairs",
        "sequence": "opposing",
        "knee_styles": ["in"],
        "spawn_domain": [[-0.6, -0.4], [-0.05, 0.05]],
        "testbed_hash": "4" * 64,
        "sequence_hash": "5" * 64,
    },
]
ENV_VARS = (
    "CWBP_FAKE_SLEEP",
    "CWBP_FAKE_CRASH",
    "CWBP_FAKE_HANG",
    "CWBP_FAKE_RAISE",
    "CWBP_FAKE_DURATION",
    "CWBP_FAKE_RATE",
    "CWBP_FAKE_ROBOT_HASH",
    "CWBP_FAKE_STAIRS_SETTINGS",
)


def clean_env(monkeypatch, markers: Path) -> None:
    """Reset the fake job's switches; "once" markers go to `markers`."""
    for name in ENV_VARS:
        monkeypatch.delenv(name, raising=False)
    markers.mkdir(exist_ok=True)
    monkeypatch.setenv("CWBP_FAKE_MARKERS", str(markers))
