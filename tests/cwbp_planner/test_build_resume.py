"""A build killed (SIGKILL) or interrupted (Ctrl-C) and resumed ends with every plan once."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cwbp_gym.dataset import read_index
from cwbp_planner.build.jobs import Target, describe_job_module, expand_jobs

_spec = importlib.util.spec_from_file_location(
    "build_fake_job_resume", Path(__file__).with_name("build_fake_job.py")
)
fake = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fake)
TRIALS = 4


@pytest.fixture(autouse=True)
def _env(monkeypatch, tmp_path: Path) -> None:
    fake.clean_env(monkeypatch, tmp_path / "markers")


def _cmd(targets: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "cwbp_planner.cli",
        "build-dataset",
        "--targets",
        str(targets),
        "--trials",
        str(TRIALS),
        "--out",
        str(out),
        "--workers",
        "2",
        "--job-fn",
        fake.FAKE_JOB,
        "--no-progress",
        *extra,
    ]


def _expected_ids() -> set[str]:
    desc = describe_job_module(fake.FAKE_JOB)
    targets = [Target.from_dict(d) for d in fake.TARGETS]
    return {
        s.job_id for s in expand_jobs(targets, trials=TRIALS, planner_config=desc.planner_config)
    }


def _start_and_wait(tmp_path: Path, n_parts: int) -> tuple[subprocess.Popen, Path, Path]:
    import json

    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps(fake.TARGETS))
    out = tmp_path / "kill-test-v1.h5"
    env = {**os.environ, "CWBP_FAKE_SLEEP": "0.6"}
    proc = subprocess.Popen(
        _cmd(targets, out),
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
        # Ctrl-C as in a terminal whatever the runner's SIGINT disposition (an ignored
        # SIGINT survives exec); the cause of the rc-0 runs was not pinned down.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    parts = out.with_name(out.name + ".parts")
    deadline = time.monotonic() + 60
    while len(list(parts.glob("*.h5"))) < n_parts:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "build made no progress"
        time.sleep(0.02)
    return proc, targets, out


def _finish(targets: Path, out: Path) -> None:
    done = subprocess.run(
        _cmd(targets, out, "--resume"), capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    ids = list(read_index(out, verify=True)["job_id"])
    assert len(ids) == len(set(ids)) and set(ids) == _expected_ids()
    assert not out.with_name(out.name + ".parts").exists()


def test_sigkill_mid_build_then_resume(tmp_path: Path) -> None:
    proc, targets, out = _start_and_wait(tmp_path, n_parts=3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert not out.exists()  # complete or absent
    kept = len(list(out.with_name(out.name + ".parts").glob("*.h5")))
    assert 3 <= kept < len(_expected_ids())
    _finish(targets, out)


def test_ctrl_c_keeps_finished_plans_then_resume(tmp_path: Path) -> None:
    proc, targets, out = _start_and_wait(tmp_path, n_parts=2)
    os.killpg(proc.pid, signal.SIGINT)  # like a terminal: the whole process group
    assert proc.wait(timeout=30) == 130, proc.stderr.read().decode()
    n = len(read_index(out, verify=True))
    assert 2 <= n < len(_expected_ids())
    _finish(targets, out)


def test_resume_adds_trials_to_a_finished_file(tmp_path: Path) -> None:
    import json

    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps(fake.TARGETS))
    out = tmp_path / "grow-v1.h5"
    first = _cmd(targets, out, "--executor", "serial")
    first[first.index("--trials") + 1] = "2"
    assert subprocess.run(first, capture_output=True, timeout=60).returncode == 0
    again = subprocess.run(first, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "--resume" in again.stderr  # never clobbers silently
    _finish(targets, out)
