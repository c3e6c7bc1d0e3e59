"""Executors: same plans everywhere; crashes and hangs retried up to a cap, never fatal."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from cwbp_gym.dataset import load_dataset, plans_equal, read_failures
from cwbp_planner.build.driver import build_dataset, build_meta
from cwbp_planner.build.executors import ProcessExecutor, RayExecutor, SerialExecutor
from cwbp_planner.build.jobs import Target, describe_job_module, expand_jobs

_spec = importlib.util.spec_from_file_location(
    "build_fake_job_exec", Path(__file__).with_name("build_fake_job.py")
)
fake = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fake)
TARGETS = [Target.from_dict(d) for d in fake.TARGETS]


@pytest.fixture(autouse=True)
def _env(monkeypatch, tmp_path: Path) -> None:
    fake.clean_env(monkeypatch, tmp_path / "markers")


def _build(out: Path, executor, trials: int = 2) -> tuple:
    desc = describe_job_module(fake.FAKE_JOB)
    specs = expand_jobs(TARGETS, trials=trials, planner_config=desc.planner_config)
    report = build_dataset(
        specs=specs,
        out=out,
        job_fn=fake.FAKE_JOB,
        executor=executor,
        meta=build_meta(desc, TARGETS, "build-test-v1"),
        progress=False,
    )
    return specs, report


def _assert_same(a: Path, b: Path) -> None:
    da, db = load_dataset(a, feasible=None), load_dataset(b, feasible=None)
    assert [p.job_id for p in da] == [p.job_id for p in db]
    assert all(plans_equal(x, y) for x, y in zip(da, db, strict=True))


def test_process_pool_matches_serial(tmp_path: Path) -> None:
    specs, rs = _build(tmp_path / "serial.h5", SerialExecutor())
    _, rp = _build(tmp_path / "pool.h5", ProcessExecutor(workers=2, job_timeout=60, max_retries=0))
    assert rs.n_plans == rp.n_plans == len(specs) == 8
    _assert_same(tmp_path / "serial.h5", tmp_path / "pool.h5")
    assert not (tmp_path / "pool.h5.parts").exists()  # journal removed once assembled


@pytest.mark.slow
def test_ray_matches_serial(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    _build(tmp_path / "serial.h5", SerialExecutor())
    _build(tmp_path / "ray.h5", RayExecutor(address=None, job_timeout=60, max_retries=0))
    _assert_same(tmp_path / "serial.h5", tmp_path / "ray.h5")


def test_crash_hang_and_error_are_recorded_not_fatal(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("CWBP_FAKE_CRASH", "once:0")  # trial 0 crashes once, then succeeds
    monkeypatch.setenv("CWBP_FAKE_HANG", "once:1")  # trial 1 hangs once: killed, resubmitted
    monkeypatch.setenv("CWBP_FAKE_RAISE", "2")  # trial 2 raises: recorded, not retried
    specs, r = _build(
        tmp_path / "ds.h5", ProcessExecutor(workers=2, job_timeout=1.0, max_retries=1), trials=3
    )
    n_trial2 = sum(s.trial == 2 for s in specs)
    assert r.n_plans == len(specs) - n_trial2 and r.failed == n_trial2
    assert r.retries == 2 * sum(s.trial == 0 for s in specs)  # every trial-0 and trial-1 job
    fails = read_failures(tmp_path / "ds.h5")
    assert {f["kind"] for f in fails} == {"error"} and len(fails) == n_trial2
    assert all("PlanInfeasible" in f["message"] and f["attempts"] == 1 for f in fails)


def test_retry_cap(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("CWBP_FAKE_CRASH", "always:0")
    specs, r = _build(
        tmp_path / "ds.h5", ProcessExecutor(workers=2, job_timeout=30, max_retries=1), trials=2
    )
    n_crash = sum(s.trial == 0 for s in specs)
    assert r.failed == n_crash and r.n_plans == len(specs) - n_crash
    fails = read_failures(tmp_path / "ds.h5")
    assert {(f["kind"], f["attempts"]) for f in fails} == {("crash", 2)}
