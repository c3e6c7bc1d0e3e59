"""Dataset benchmark: load time, file size per plan, build throughput (1 and 2 workers).

Plans are synthetic but of realistic size: the G1's 27-DoF locked model (nq 34, nv 33,
nu 27), 15 s at 50 Hz (751 knots), 5 contact phases, 7 Bezier-guided frames. The build
uses the fake job of the tests (a synthetic plan after a fixed sleep standing in for the
planner's compute), so throughput measures the pipeline's overhead against its ideal
(workers / sleep). Run: ``.venv/bin/python benchmarks/bench_dataset.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from cwbp_gym.dataset import DatasetMeta, load_dataset, sha256_file, write_dataset
from cwbp_gym.dataset.synthetic import synthetic_layout, synthetic_plan
from cwbp_planner.build.driver import build_dataset, build_meta
from cwbp_planner.build.executors import ProcessExecutor
from cwbp_planner.build.jobs import Target, describe_job_module, expand_jobs

ROOT = Path(__file__).resolve().parents[1]
FAKE_JOB = f"{ROOT / 'tests' / 'cwbp_planner' / 'build_fake_job.py'}:run_job"
DURATION, RATE = 15.0, 50.0  # [s], [Hz]


def bench_load(folder: Path, n_plans: int) -> list[tuple[str, str]]:
    layout = synthetic_layout()
    meta = DatasetMeta(
        name="bench-v1",
        layout=layout,
        robot_model_hash="bench",
        planner_config={},
        testbed_hashes={},
        sequence_hashes={},
        package_version="bench",
        git_revision="bench",
    )
    plans = [
        synthetic_plan(
            seed=i,
            layout=layout,
            duration=DURATION,
            rate=RATE,
            testbed=("Hole", "ObstructedHole", "TiltedStairs")[i % 3],
            initial_base_xy=(-1.0 + 0.01 * i, 0.0),
        )
        for i in range(n_plans)
    ]
    path = folder / "bench-v1.h5"
    t0 = time.perf_counter()
    write_dataset(path, meta, plans)
    t_write = time.perf_counter() - t0
    # Loads skip the sha256, which a process computes once per file (cached): timed apart.
    t_load = min(_timed(lambda: load_dataset(path, feasible=None, verify=False)) for _ in range(3))
    t_hash = min(_timed(lambda: sha256_file(path)) for _ in range(3))
    t_one = min(
        _timed(lambda: load_dataset(path, testbed="Hole", feasible=None, verify=False))
        for _ in range(3)
    )
    ds = load_dataset(path, feasible=None)
    t0 = time.perf_counter()
    for _ in range(1000):
        ds.closest_plan((-0.8, 0.02))
    t_closest = (time.perf_counter() - t0) / 1000
    size = path.stat().st_size
    return [
        (f"write {n_plans} plans", f"{t_write:.2f} s"),
        (f"load all {n_plans} plans into memory", f"{t_load:.3f} s"),
        ("  sha256 verification (once per process and file)", f"{t_hash:.3f} s"),
        (f"  one testbed ({n_plans // 3 + 1} plans)", f"{t_one:.3f} s"),
        ("closest_plan query", f"{t_closest * 1e6:.0f} us"),
        ("file size", f"{size / 1e6:.1f} MB"),
        ("file size per plan", f"{size / n_plans / 1e6:.2f} MB"),
    ]


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def bench_build(folder: Path, n_jobs: int, sleep: float, workers: int) -> tuple[str, str]:
    os.environ.update(
        CWBP_FAKE_SLEEP=str(sleep), CWBP_FAKE_DURATION=str(DURATION), CWBP_FAKE_RATE=str(RATE)
    )
    desc = describe_job_module(FAKE_JOB)
    target = Target(
        testbed="Hole",
        sequence="step_over",
        knee_styles=("in",),
        spawn_domain=((-1.0, -0.8), (-0.1, 0.1)),
        testbed_hash="0" * 64,
        sequence_hash="0" * 64,
    )
    specs = expand_jobs([target], trials=n_jobs, planner_config=desc.planner_config)
    out = folder / f"build-w{workers}-v1.h5"
    t0 = time.perf_counter()
    build_dataset(
        specs=specs,
        out=out,
        job_fn=FAKE_JOB,
        executor=ProcessExecutor(workers=workers, job_timeout=600, max_retries=0),
        meta=build_meta(desc, [target], out.stem),
        progress=False,
    )
    rate = n_jobs / (time.perf_counter() - t0) * 3600
    ideal = workers / sleep * 3600
    return (
        f"build throughput, {workers} worker(s), {n_jobs} jobs of {sleep} s",
        f"{rate:,.0f} plans/h ({rate / ideal:.0%} of ideal {ideal:,.0f})",
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=50, help="plans in the load benchmark")
    ap.add_argument("--jobs", type=int, default=16, help="jobs per build benchmark")
    ap.add_argument("--sleep", type=float, default=0.5, help="fake planner time per job [s]")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = bench_load(Path(tmp), a.plans)
        rows += [bench_build(Path(tmp), a.jobs, a.sleep, w) for w in (1, 2)]
    width = max(len(k) for k, _ in rows)
    print(
        json.dumps(
            {"plan": f"27-DoF, {DURATION:g} s at {RATE:g} Hz, float64", "cpus": os.cpu_count()}
        )
    )
    print(f"{'measure':<{width}}  value")
    print(f"{'-' * width}  {'-' * 40}")
    for k, v in rows:
        print(f"{k:<{width}}  {v}")


if __name__ == "__main__":
    main()
