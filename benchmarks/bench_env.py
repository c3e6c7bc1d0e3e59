"""Cost of a `G1ConfinedTrack-*` env step against raw `mujoco.mj_step`, on one core.

For each testbed: run the env (domain randomisation on, zero residual, auto-reset) for
``--steps`` policy steps; after every step, time ``decimation`` raw `mujoco.mj_step` calls
of the same model from the state that step started in, with the same controls and applied
forces, on a second `MjData`. Both see the same contacts and the same machine load, so the
ratio is the env's own overhead (action check, pushes, observation, reward, termination,
info). Resets are timed apart. Target: ratio <= 1.3.

``python benchmarks/bench_env.py [--steps 3000] [--dataset dev.h5]`` (without
``--dataset`` a development dataset of standing plans is written to a temp folder).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from cwbp_gym.envs.devdata import write_dev_dataset
from cwbp_gym.envs.g1_confined_track import G1ConfinedTrackEnv
from cwbp_gym.envs.registration import ENV_IDS


def bench(testbed: str, dataset: str, steps: int) -> dict[str, float]:
    env = G1ConfinedTrackEnv(testbed, dataset=dataset)
    m, d = env.model, env.data
    pre, raw = mujoco.MjData(m), mujoco.MjData(m)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    env.reset(seed=0)
    for _ in range(200):  # warm-up: caches, references
        if any(env.step(action)[2:4]):
            env.reset()
    step_ns, raw_ns, reset_ns, resets = 0, 0, 0, 0
    env.reset(seed=1)
    for _ in range(steps):
        mujoco.mj_copyData(pre, m, d)
        t0 = time.perf_counter_ns()
        _, _, term, trunc, _ = env.step(action)
        step_ns += time.perf_counter_ns() - t0
        # the same substeps, raw, right after (paired in time against load changes)
        mujoco.mj_copyData(raw, m, pre)
        raw.ctrl[:], raw.xfrc_applied[:] = d.ctrl, d.xfrc_applied
        t0 = time.perf_counter_ns()
        for _ in range(env.config.sim.decimation):
            mujoco.mj_step(m, raw)
        raw_ns += time.perf_counter_ns() - t0
        if term or trunc:
            t0 = time.perf_counter_ns()
            env.reset()
            reset_ns += time.perf_counter_ns() - t0
            resets += 1
    env.close()
    return {
        "env_us": step_ns / steps / 1e3,
        "raw_us": raw_ns / steps / 1e3,
        "reset_ms": reset_ns / max(resets, 1) / 1e6,
        "resets": resets,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="policy steps per testbed")
    ap.add_argument("--dataset", default=None, help="dataset file (default: dev dataset)")
    ap.add_argument("--core", type=int, default=0, help="CPU core to pin to")
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.core})
    with tempfile.TemporaryDirectory() as tmp:
        dataset = args.dataset or str(write_dev_dataset(Path(tmp) / "dev.h5"))
        rows = [(i, bench(t, dataset, args.steps)) for i, t in ENV_IDS.items()]
    print(
        f"{'env id':36s} {'env step':>10s} {'raw x4':>10s} {'ratio':>6s} {'steps/s':>8s} "
        f"{'reset':>8s}"
    )
    for env_id, r in rows:
        print(
            f"{env_id:36s} {r['env_us']:8.1f}us {r['raw_us']:8.1f}us "
            f"{r['env_us'] / r['raw_us']:6.2f} {1e6 / r['env_us']:8.0f} {r['reset_ms']:6.2f}ms"
        )
    print(
        "ratio = env step / the same number of raw mj_step substeps from the same states "
        "(target <= 1.3); reset = mean env.reset()"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
