"""Executors run job specs and yield `Outcome`s as jobs finish, in any order.

- `SerialExecutor`: in this process, one job at a time (debugging, reference results).
- `ProcessExecutor`: a spawn-context pool of dedicated worker processes. A worker that
  dies (crash) or overruns `job_timeout` (hang, killed) is replaced; its job is
  resubmitted up to `max_retries` times, then reported as failed. Neither stops the rest.
  An exception raised by the job function is deterministic: reported, not retried.
- `RayExecutor`: the same contract on a Ray cluster (``pip install 'cwbp[ray]'``). Each
  node checks that its robot model hash (from the job module's ``describe_planner``) is
  the driver's before it runs a job; a node that differs stops the build with a
  `CwbpError` naming it (finished plans stay in the journal for ``--resume``).

The job function is passed by import path and resolved inside each worker.
"""

from __future__ import annotations

import collections
import faulthandler
import functools
import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import signal
import socket
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from cwbp_gym.dataset import Plan
from cwbp_gym.errors import CwbpError, MissingDependencyError
from cwbp_planner.build.jobs import JobSpec, describe_job_module, load_callable

__all__ = ["Outcome", "ProcessExecutor", "RayExecutor", "SerialExecutor", "make_executor"]


@dataclass(frozen=True)
class Outcome:
    """One event of a job: its plan, or a failure (`final` False: it will be retried)."""

    spec: JobSpec
    kind: str  # "ok", "crash", "timeout" or "error"
    attempts: int  # attempts made so far, >= 1
    plan: Plan | None = None
    message: str = ""
    final: bool = True

    @classmethod
    def of(cls, spec: JobSpec, kind: str, attempts: int, payload: Any, final: bool = True):
        """The outcome of a ``(kind, payload)`` job result: the plan when ``kind`` is "ok",
        else the failure message."""
        ok = kind == "ok"
        return cls(
            spec,
            kind,
            attempts,
            plan=payload if ok else None,
            message="" if ok else payload,
            final=final,
        )


def _run_one(fn: Any, spec: JobSpec) -> tuple[str, Any]:
    try:
        plan = fn(spec)
        if not isinstance(plan, Plan):
            return "error", f"TypeError: job function returned {type(plan).__name__}, not Plan"
        return "ok", plan
    except Exception as exc:
        return "error", f"{type(exc).__name__}: {exc}"


class SerialExecutor:
    """Runs jobs in this process in order; no timeouts, and a crash takes the driver down."""

    def run(self, specs: Sequence[JobSpec], job_fn: str) -> Iterator[Outcome]:
        fn = load_callable(job_fn)
        for spec in specs:
            kind, payload = _run_one(fn, spec)
            yield Outcome.of(spec, kind, 1, payload)


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(3)  # the driver is gone (even by SIGKILL): do not linger


def _worker_main(conn: mpc.Connection, job_fn: str, parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    faulthandler.enable()  # a native crash prints the Python stack it happened under
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    try:
        fn = load_callable(job_fn)
    except Exception as exc:
        fn = functools.partial(_raise, f"{type(exc).__name__}: {exc}")
    conn.send(("ready", None))  # job timeouts start after the (possibly slow) imports
    while True:
        try:
            spec = conn.recv()
        except (EOFError, OSError):
            return
        if spec is None:
            return
        try:
            conn.send(_run_one(fn, spec))
        except (BrokenPipeError, OSError):
            return


def _raise(message: str, spec: JobSpec) -> Plan:
    raise RuntimeError(f"worker could not load the job function: {message}")


@dataclass
class _Worker:
    proc: Any  # multiprocessing.context.SpawnProcess
    conn: mpc.Connection
    ready: bool = False
    job: tuple[JobSpec, int] | None = None
    started: float = 0.0

    def stop(self, *, kill: bool) -> None:
        if kill:
            self.proc.kill()
        else:
            try:
                self.conn.send(None)
            except OSError:
                pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout=5)
        self.conn.close()


@dataclass(frozen=True, kw_only=True)
class ProcessExecutor:
    workers: int  # worker processes
    job_timeout: float | None  # [s] wall time per attempt before the worker is killed
    max_retries: int  # resubmissions after a crash or timeout
    _failed_starts: list[int] = field(default_factory=lambda: [0], repr=False)

    def _spawn(self, job_fn: str) -> _Worker:
        ctx = mp.get_context("spawn")
        parent_end, child_end = ctx.Pipe()
        proc = ctx.Process(
            target=_worker_main,
            args=(child_end, job_fn, os.getpid()),
            daemon=True,
            name="cwbp-build-worker",
        )
        proc.start()
        child_end.close()
        return _Worker(proc, parent_end)

    def run(self, specs: Sequence[JobSpec], job_fn: str) -> Iterator[Outcome]:
        pending = collections.deque((s, 1) for s in specs)
        pool = [self._spawn(job_fn) for _ in range(min(self.workers, len(specs)))]
        try:
            while pending or any(w.job for w in pool):
                for w in pool:
                    if w.ready and w.job is None and pending:
                        w.job, w.started = pending.popleft(), time.monotonic()
                        w.conn.send(w.job[0])
                busy = [w for w in pool if w.job or not w.ready]
                mpc.wait(
                    [w.conn for w in busy] + [w.proc.sentinel for w in busy],
                    timeout=self._wait_time([w for w in busy if w.job]),
                )
                for i, w in enumerate(pool):
                    if not w.ready:
                        pool[i] = self._start_up(w, job_fn)
                        continue
                    event = self._check(w)
                    if event is None:
                        continue
                    spec, attempt = w.job  # type: ignore[misc]
                    w.job = None
                    kind, payload = event
                    if kind in ("crash", "timeout"):
                        w.stop(kill=True)
                        pool[i] = self._spawn(job_fn)
                        retry = attempt <= self.max_retries
                        if retry:
                            pending.append((spec, attempt + 1))
                        yield Outcome(spec, kind, attempt, message=payload, final=not retry)
                    else:
                        yield Outcome.of(spec, kind, attempt, payload)
        finally:
            for w in pool:
                w.stop(kill=w.job is not None)

    def _start_up(self, w: _Worker, job_fn: str) -> _Worker:
        """Mark `w` ready once it says so; replace it if it died starting (capped)."""
        try:
            if w.conn.poll():
                w.conn.recv()
                w.ready = True
                self._failed_starts[0] = 0
            return w
        except (EOFError, OSError):
            pass
        if w.proc.is_alive():
            return w
        w.stop(kill=True)
        self._failed_starts[0] += 1
        if self._failed_starts[0] > 3:
            raise CwbpError(
                f"build workers die while starting (exit code {w.proc.exitcode}); "
                f"try --executor serial to see why {job_fn} does not load"
            )
        return self._spawn(job_fn)

    def _wait_time(self, busy: list[_Worker]) -> float:
        if self.job_timeout is None or not busy:
            return 1.0
        left = min(w.started + self.job_timeout - time.monotonic() for w in busy)
        return min(1.0, max(0.0, left))

    def _check(self, w: _Worker) -> tuple[str, Any] | None:
        if w.job is None:
            return None
        try:
            if w.conn.poll():
                return w.conn.recv()
        except (EOFError, OSError):
            pass
        else:
            if w.proc.is_alive():
                elapsed = time.monotonic() - w.started
                if self.job_timeout is not None and elapsed > self.job_timeout:
                    limit = self.job_timeout
                    return "timeout", f"no result after {elapsed:.1f} s (limit {limit} s)"
                return None
        w.proc.join(timeout=1)
        return "crash", f"worker died (exit code {w.proc.exitcode})"


def _ray_task(job_fn: str, spec: JobSpec, robot_model_hash: str) -> tuple[str, Any]:
    """One job on a Ray node; ("refused", why) when the node's robot model is not the
    driver's (another `example-robot-data` or `cwbp` there would plan another robot)."""
    try:
        node_hash = _node_robot_model_hash(job_fn)
    except Exception as exc:
        return "error", f"{type(exc).__name__}: {exc}"
    if node_hash != robot_model_hash:
        return "refused", (
            f"node {socket.gethostname()} has robot model {node_hash[:16]}, the driver "
            f"{robot_model_hash[:16]}"
        )
    return _run_one(_cached_callable(job_fn), spec)


@functools.lru_cache(maxsize=4)
def _cached_callable(job_fn: str) -> Any:
    return load_callable(job_fn)


@functools.lru_cache(maxsize=4)
def _node_robot_model_hash(job_fn: str) -> str:
    """The robot model hash this process's job module reports (cached per worker)."""
    return describe_job_module(job_fn).robot_model_hash


def _require_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MissingDependencyError("--executor ray needs Ray: pip install 'cwbp[ray]'") from None
    return ray


@dataclass(frozen=True, kw_only=True)
class RayExecutor:
    """Jobs as Ray tasks (one CPU each); retries and timeouts handled as in ProcessExecutor."""

    address: str | None  # "HOST:PORT" of a head node, "auto", "ray://host:10001", None: local
    job_timeout: float | None
    max_retries: int

    def run(self, specs: Sequence[JobSpec], job_fn: str) -> Iterator[Outcome]:
        ray = _require_ray()
        robot = describe_job_module(job_fn).robot_model_hash  # every node must match it
        self._connect(ray)
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        pending = collections.deque((s, 1) for s in specs)
        inflight: dict[Any, tuple[JobSpec, int, float]] = {}
        try:
            while pending or inflight:
                while pending and len(inflight) < slots:
                    spec, attempt = pending.popleft()
                    ref = task.remote(job_fn, spec, robot)
                    inflight[ref] = (spec, attempt, time.monotonic())
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0)
                now = time.monotonic()
                for ref in list(inflight):
                    spec, attempt, t0 = inflight[ref]
                    if ref in ready:
                        try:
                            kind, payload = ray.get(ref)
                        except ray.exceptions.RayError as exc:
                            kind, payload = "crash", f"{type(exc).__name__}: {exc}"
                        if kind == "refused":
                            raise _refusal(payload, job_fn)
                    elif self.job_timeout is not None and now - t0 > self.job_timeout:
                        ray.cancel(ref, force=True)
                        kind, payload = "timeout", f"no result after {now - t0:.1f} s"
                    else:
                        continue
                    del inflight[ref]
                    retry = kind in ("crash", "timeout") and attempt <= self.max_retries
                    if retry:
                        pending.append((spec, attempt + 1))
                    yield Outcome.of(spec, kind, attempt, payload, final=not retry)
        finally:
            for ref in inflight:
                ray.cancel(ref, force=True)

    def _connect(self, ray: Any) -> None:
        """`ray.init`, with a `CwbpError` that says how to fix a missing token or cluster
        (checked first: Ray itself keeps retrying an address where nothing listens)."""
        where = self.address or "a new local cluster"
        if self.address not in (None, "auto") and not _listening(self.address):
            raise CwbpError(
                f"nothing answers at --address {self.address}: start the head node there with "
                "`ray start --head --port PORT` (README: Scale-out) or fix the address"
            )
        try:
            ray.init(address=self.address, ignore_reinit_error=True, log_to_driver=False)
        except ray.exceptions.AuthenticationError:
            raise CwbpError(
                f"Ray refused the connection to {where}: this shell has no or another cluster "
                "token; export RAY_AUTH_TOKEN=<the token the head node was started with> "
                "(or copy the head's ~/.ray/auth_token here) and run again"
            ) from None
        except ConnectionError as exc:
            raise CwbpError(
                f"no Ray cluster at {where} ({exc}); start one with `ray start --head` "
                "(README: Scale-out) or pass its address as --address HOST:PORT"
            ) from None


def _listening(address: str, timeout: float = 5.0) -> bool:
    """Whether a TCP connection to ``[ray://]HOST:PORT`` opens within ``timeout`` [s]."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return True
    except (OSError, ValueError):
        return False


def _refusal(why: str, job_fn: str) -> CwbpError:
    return CwbpError(
        f"{why}: its plans would be for another robot, so the build stops. Install the "
        "driver's cwbp and example-robot-data versions on every node (each node's "
        f"{job_fn.rpartition(':')[0]}:describe_planner() must report the driver's "
        "robot_model_hash), then run again with --resume: finished plans are kept"
    )


def make_executor(
    kind: str,
    *,
    workers: int,
    job_timeout: float | None,
    max_retries: int,
    address: str | None = None,
) -> SerialExecutor | ProcessExecutor | RayExecutor:
    """`kind` is "process", "ray" or "serial"."""
    if kind == "process":
        return ProcessExecutor(workers=workers, job_timeout=job_timeout, max_retries=max_retries)
    if kind == "ray":
        _require_ray()
        return RayExecutor(address=address, job_timeout=job_timeout, max_retries=max_retries)
    if kind == "serial":
        return SerialExecutor()
    raise ValueError(f"unknown executor {kind!r}; choose process, ray or serial")
