"""Env steps/s of the batched `G1ConfinedTrack` against ``num_envs``, as ratios to raw
physics measured in the same run.

Rows: the single env (N env steps one after the other in one process, on min(N, 4)
env instances in turn: each holds ~80 MB of model and references; raw: as many ×
``decimation`` `mujoco.mj_step` calls), `mujoco.batch` (`G1ConfinedTrackVecEnv` on all
CPU cores; raw: ``Batch.step(nstep=decimation)`` of the same worlds) and MuJoCo Warp on
its CPU device (raw: ``decimation`` ``mujoco_warp.step`` calls of the same worlds). Each
raw block is timed between env blocks of the same worlds (domain randomisation on, zero
residual, auto-reset), so both see the same contacts and machine load; the ratio is
env time / raw time per env step, the median over ``--repeats`` interleaved pairs.
Target: `mujoco.batch` at 64 worlds <= 1.3x.

``python benchmarks/bench_vec_env.py [--num-envs 1 16 64 256] [--steps 40]
[--backends single mujoco warp] [--dataset dev.h5]`` (without ``--dataset`` a
development dataset of standing plans is written to a temp folder).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import torch

from cwbp_gym.envs.devdata import write_dev_dataset
from cwbp_gym.envs.g1_confined_track import G1ConfinedTrackEnv


def _pair(env_block: Callable[[], None], raw_block: Callable[[], None], repeats: int):
    """(median env seconds, median raw seconds, median ratio) over interleaved blocks."""
    env_t, raw_t = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        env_block()
        env_t.append(time.perf_counter() - t)
        t = time.perf_counter()
        raw_block()
        raw_t.append(time.perf_counter() - t)
    ratios = [e / r for e, r in zip(env_t, raw_t, strict=True)]
    return statistics.median(env_t), statistics.median(raw_t), statistics.median(ratios)


def bench_single(testbed: str, dataset: str, n: int, steps: int, repeats: int) -> tuple:
    """``n`` env steps per policy step, on ``min(n, 4)`` instances in turn."""
    envs = [G1ConfinedTrackEnv(testbed, dataset=dataset) for _ in range(min(n, 4))]
    steps = steps * n // len(envs)
    raws = [mujoco.MjData(e.model) for e in envs]
    zero = np.zeros(27)
    for i, e in enumerate(envs):
        e.reset(seed=i)

    def env_block() -> None:
        for e in envs:
            for _ in range(steps):
                _, _, term, trunc, _ = e.step(zero)
                if term or trunc:
                    e.reset()

    def raw_block() -> None:
        for e, d in zip(envs, raws, strict=True):
            mujoco.mj_copyData(d, e.model, e.data)
            for _ in range(steps * e.config.sim.decimation):
                mujoco.mj_step(e.model, d)

    env_block()
    return _pair(env_block, raw_block, repeats)


def bench_vec(backend: str, testbed: str, dataset: str, n: int, steps: int, repeats: int) -> tuple:
    from cwbp_gym.vec import G1ConfinedTrackVecEnv

    env = G1ConfinedTrackVecEnv(testbed, num_envs=n, backend=backend, dataset=dataset)
    zero = torch.zeros(n, env.nu, device=env.device)
    dec = env.config.sim.decimation
    if backend == "mujoco":
        batch = env.sim.batch

        def raw_step() -> None:
            batch.step(nstep=dec)
    else:
        import mujoco_warp as mjw

        def raw_step() -> None:
            for _ in range(dec):
                mjw.step(env.sim.m, env.sim.d)

    def env_block() -> None:
        for _ in range(steps):
            env.step(zero)

    def raw_block() -> None:
        state = env.sim.qpos.clone(), env.sim.qvel.clone(), env.sim.time.clone()
        for _ in range(steps):
            raw_step()
        env.sim.qpos[:], env.sim.qvel[:], env.sim.time[:] = state

    env_block()
    return _pair(env_block, raw_block, repeats)


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--num-envs", type=int, nargs="+", default=[1, 16, 64, 256])
    ap.add_argument("--steps", type=int, default=40, help="policy steps per timed block")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved env/raw pairs")
    ap.add_argument("--backends", nargs="+", default=["single", "mujoco", "warp"])
    ap.add_argument("--testbed", default="Hole")
    ap.add_argument("--dataset", default=None)
    args = ap.parse_args(argv)
    dataset = args.dataset
    if dataset is None:
        dataset = str(write_dev_dataset(Path(tempfile.mkdtemp()) / "dev.h5", duration=4.0))
    if "warp" in args.backends:
        import warp as wp

        wp.config.quiet = True
    rows = []
    print(f"{os.cpu_count()} CPU cores, torch {torch.__version__}, mujoco {mujoco.__version__}")
    print(f"{'backend':>8} {'num_envs':>8} {'env steps/s':>12} {'raw steps/s':>12} {'ratio':>6}")
    for backend in args.backends:
        for n in args.num_envs:
            steps = args.steps
            if backend == "single":
                env_s, raw_s, ratio = bench_single(args.testbed, dataset, n, steps, args.repeats)
            else:
                env_s, raw_s, ratio = bench_vec(backend, args.testbed, dataset, n, steps,
                                                args.repeats)  # fmt: skip
            row = {"backend": backend, "num_envs": n, "env_steps_per_s": n * steps / env_s,
                   "raw_steps_per_s": n * steps / raw_s, "ratio": ratio}  # fmt: skip
            rows.append(row)
            print(f"{backend:>8} {n:>8} {row['env_steps_per_s']:>12.0f} "
                  f"{row['raw_steps_per_s']:>12.0f} {ratio:>6.2f}", flush=True)  # fmt: skip
    return rows


if __name__ == "__main__":
    main()
