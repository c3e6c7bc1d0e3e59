"""The README's Ray cluster recipe, as written: a token, a head node on localhost,
``build-dataset --executor ray --address 127.0.0.1:PORT`` (slow). Without a cluster: a
node whose robot model hash is not the driver's refuses its jobs, and an address where
nothing listens is a clear error."""

from __future__ import annotations

import importlib.util
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from cwbp_gym.dataset import load_dataset, plans_equal
from cwbp_gym.errors import CwbpError
from cwbp_planner.build import executors
from cwbp_planner.build.jobs import Target, expand_jobs

_spec = importlib.util.spec_from_file_location(
    "build_fake_job_ray_cluster", Path(__file__).with_name("build_fake_job.py")
)
fake = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fake)
BIN = Path(sys.executable).parent  # the venv's console scripts: ray, cwbp-planner


@pytest.fixture(autouse=True)
def _env(monkeypatch, tmp_path: Path) -> None:
    fake.clean_env(monkeypatch, tmp_path / "markers")


def test_node_with_another_robot_model_refuses_jobs(monkeypatch) -> None:
    spec = expand_jobs([Target.from_dict(fake.TARGETS[0])], trials=1, planner_config={})[0]
    executors._node_robot_model_hash.cache_clear()
    kind, _ = executors._ray_task(fake.FAKE_JOB, spec, "fake-robot")
    assert kind == "ok"
    monkeypatch.setenv("CWBP_FAKE_ROBOT_HASH", "other-robot")  # this "node" has another model
    executors._node_robot_model_hash.cache_clear()
    kind, why = executors._ray_task(fake.FAKE_JOB, spec, "fake-robot")
    executors._node_robot_model_hash.cache_clear()
    assert kind == "refused" and "robot model other-robot" in why and "driver fake-robot" in why
    message = str(executors._refusal(why, fake.FAKE_JOB))
    assert "example-robot-data" in message and "--resume" in message


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_address_where_nothing_listens_is_a_clear_error() -> None:
    pytest.importorskip("ray")
    executor = executors.RayExecutor(
        address=f"127.0.0.1:{_free_port()}", job_timeout=None, max_retries=0
    )
    with pytest.raises(CwbpError, match=r"nothing answers at --address 127\.0\.0\.1:\d+"):
        list(executor.run([], fake.FAKE_JOB))


def _build(
    out: Path, targets: Path, env: dict[str, str], *executor: str
) -> subprocess.CompletedProcess[str]:
    """``cwbp-planner build-dataset`` of two trials per target, run as a user would."""
    cmd = [str(BIN / "cwbp-planner"), "build-dataset", "--targets", str(targets),
           "--trials", "2", "--out", str(out), "--job-fn", fake.FAKE_JOB, "--no-progress",
           *executor]  # fmt: skip
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)


def _ray(*args: str, env: dict[str, str]) -> subprocess.Popen:
    """``ray ARGS --block``: the node lives as long as this process (see `_stop`)."""
    cmd = [str(BIN / "ray"), *args, "--disable-usage-stats", "--block"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stop(node: subprocess.Popen) -> None:
    """End a ``--block`` node: it stops its own processes (raylet, GCS, workers) only,
    where `ray stop` would stop every Ray node of this user on the machine."""
    node.terminate()
    try:
        node.wait(timeout=60)
    except subprocess.TimeoutExpired:
        node.kill()
        node.wait(timeout=30)


def _wait_for_cpus(address: str, env: dict[str, str], cpus: int, nodes: list) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        assert all(n.poll() is None for n in nodes), "a `ray start` exited"
        status = subprocess.run([str(BIN / "ray"), "status", "--address", address], env=env,
                                capture_output=True, text=True, timeout=60)  # fmt: skip
        if status.returncode == 0 and f"/{cpus}.0 CPU" in status.stdout:
            return
        time.sleep(1)
    raise AssertionError(f"the cluster at {address} has not {cpus} CPUs after 120 s")


@pytest.mark.slow
def test_cluster_recipe_on_localhost(tmp_path: Path) -> None:
    """README, Scale-out: a token, a head node, a worker node (both here, one CPU each),
    then build-dataset --executor ray --address HEAD:PORT: the local executor's plans."""
    pytest.importorskip("ray")
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps(fake.TARGETS[:1]))  # Hole step_over, knees in and out
    # Ray's socket paths must stay short (a UNIX socket path is at most 107 bytes).
    ray_tmp = Path(tempfile.mkdtemp(prefix="cwbp-ray-", dir="/tmp"))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "CWBP_FAKE_"))}
    env.update(HOME=str(tmp_path), RAY_AUTH_TOKEN=secrets.token_hex(32))  # ~/.ray untouched
    address = f"127.0.0.1:{_free_port()}"
    port = address.rpartition(":")[2]
    nodes = [_ray("start", "--head", "--port", port, "--num-cpus", "1", "--temp-dir",
                  str(ray_tmp), env=env)]  # fmt: skip
    try:
        _wait_for_cpus(address, env, 1, nodes)
        nodes.append(_ray("start", "--address", address, "--num-cpus", "1", env=env))
        _wait_for_cpus(address, env, 2, nodes)
        local = _build(tmp_path / "local-v1.h5", targets, env, "--executor", "process")
        assert local.returncode == 0, local.stderr
        t0 = time.monotonic()
        ray = _build(tmp_path / "ray-v1.h5", targets, env, "--executor", "ray", "--address",
                     address)  # fmt: skip
        assert ray.returncode == 0, ray.stderr
        print(f"build on the two-node cluster: {time.monotonic() - t0:.1f} s")
        assert "4 plans; this run 4 planned" in ray.stdout
        a, b = load_dataset(tmp_path / "local-v1.h5"), load_dataset(tmp_path / "ray-v1.h5")
        assert [p.job_id for p in a] == [p.job_id for p in b]
        assert all(plans_equal(x, y) for x, y in zip(a, b, strict=True))

        other = {**env, "CWBP_FAKE_ROBOT_HASH": "other-robot"}  # the driver's model differs
        refused = _build(tmp_path / "refused-v1.h5", targets, other, "--executor", "ray",
                         "--address", address)  # fmt: skip
        assert refused.returncode == 2, refused.stderr
        assert "robot model fake-robot, the driver other-robot" in refused.stderr
        assert not (tmp_path / "refused-v1.h5").exists()

        no_token = {k: v for k, v in env.items() if k != "RAY_AUTH_TOKEN"}
        denied = _build(tmp_path / "denied-v1.h5", targets, no_token, "--executor", "ray",
                        "--address", address)  # fmt: skip
        assert denied.returncode == 2 and "export RAY_AUTH_TOKEN" in denied.stderr
    finally:
        for node in reversed(nodes):
            _stop(node)
        shutil.rmtree(ray_tmp, ignore_errors=True)
