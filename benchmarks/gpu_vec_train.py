"""The paper's training scale on a GPU: MuJoCo Warp throughput, then a fixed-budget rsl-rl
run with traversal rate and learning curve. Ready to run as it is wherever a CUDA GPU
and the ``warp`` extra exist:

    python benchmarks/gpu_vec_train.py --device cuda:0 --out runs/gpu_hole \\
        [--env G1ConfinedTrack-Hole-v0] [--dataset ...] [--worlds 1024 4096 8192] \\
        [--train-envs 4096] [--total-steps 2e7] [--eval-every 50]

1. Throughput: for each ``--worlds`` count, env steps/s of the batched env (Table I on,
   zero residual, auto-reset) and of raw physics (``decimation`` ``mujoco_warp.step``
   calls, CUDA-graph captured as the env's are) on the same worlds; the ratio; whether
   the 1e5 env steps/s target at 4096 worlds is met (2e8 steps then take < 1 h).
2. Training: the paper's PPO (``examples/rsl_rl_ppo.toml``: actor [1024, 512, 256],
   critic [2048, 1024, 512], 24 steps per env and iteration) for ``--total-steps`` on
   ``--train-envs`` worlds; every ``--eval-every`` iterations the deterministic policy
   is evaluated on ``--eval-worlds`` worlds from step 0 of their plans with full
   randomisation (`cwbp_gym.evaluate.SuccessCriterion` at the plan's end).

Writes ``throughput.csv``, ``curve.csv`` (the columns of ``examples/train_rsl_rl.py``)
and ``curve.png`` to ``--out`` and prints both tables. ``--device cpu`` runs the same
script on `mujoco.batch` (small ``--worlds`` and ``--total-steps`` only: a smoke test).
"""

from __future__ import annotations

import argparse
import copy
import csv
import importlib.util
import math
import time
from pathlib import Path
from typing import Any

import torch

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example(name: str) -> Any:
    spec = importlib.util.spec_from_file_location(f"cwbp_example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def throughput(args: argparse.Namespace, n: int, steps: int) -> dict[str, float]:
    """Env and raw env steps/s of ``n`` worlds."""
    from cwbp_gym.vec import G1ConfinedTrackVecEnv

    env = G1ConfinedTrackVecEnv(args.testbed, num_envs=n, device=args.device,
                                dataset=args.dataset)  # fmt: skip
    zero = torch.zeros(n, env.nu, device=env.device)
    for _ in range(10):  # compile, capture the graph, warm caches
        env.step(zero)
    _sync(env.device)
    t = time.perf_counter()
    for _ in range(steps):
        env.step(zero)
    _sync(env.device)
    env_s = time.perf_counter() - t
    raw_s = _raw(env, steps)
    env.close()
    return {"worlds": n, "env_steps_per_s": n * steps / env_s,
            "raw_steps_per_s": n * steps / raw_s, "ratio": env_s / raw_s}  # fmt: skip


def _raw(env: Any, steps: int) -> float:
    """Seconds of ``steps`` × ``decimation`` raw physics steps of the env's worlds."""
    dec = env.config.sim.decimation
    if env.backend_name == "mujoco":
        t = time.perf_counter()
        for _ in range(steps):
            env.sim.batch.step(nstep=dec)
        return time.perf_counter() - t
    import mujoco_warp as mjw
    import warp as wp

    sim = env.sim
    with wp.ScopedDevice(sim.wp_device):
        if env.device.type == "cuda":
            with wp.ScopedCapture() as capture:
                for _ in range(dec):
                    mjw.step(sim.m, sim.d)
            wp.capture_launch(capture.graph)
        _sync(env.device)
        t = time.perf_counter()
        for _ in range(steps):
            if env.device.type == "cuda":
                wp.capture_launch(capture.graph)
            else:
                for _ in range(dec):
                    mjw.step(sim.m, sim.d)
        _sync(env.device)
    return time.perf_counter() - t


def traversal(env: Any, actor: Any, criterion: Any) -> dict[str, float]:
    """Every world runs one episode from step 0 of a plan with the deterministic policy:
    (traversal rate, mean return, mean episode time [s]). Success: the plan's end
    reached without termination, base and mean frame errors within ``criterion``."""
    B, dev = env.num_envs, env.device
    env.reset_worlds(torch.arange(B, device=dev), step=torch.zeros(B, dtype=torch.long,
                                                                   device=dev))  # fmt: skip
    obs = env.observe()
    active = torch.ones(B, dtype=torch.bool, device=dev)
    success = torch.zeros(B, dtype=torch.bool, device=dev)
    ret = torch.zeros(B, device=dev)
    length = torch.zeros(B, device=dev)
    s = env.observation_structure["critic"]
    from tensordict import TensorDict

    with torch.inference_mode():
        for _ in range(env.max_episode_length):
            td = TensorDict({"policy": obs["policy"]}, batch_size=[B], device=dev)
            obs, reward, term, trunc, extras = env.step(actor(td))
            ret += reward * active
            length += active.float()
            done = (term | trunc) & active
            if bool(done.any()):
                final = extras.get("final_obs", obs)["critic"]
                base = torch.linalg.vector_norm(final[:, s["base_pos_error"]], dim=1)
                frames = torch.linalg.vector_norm(
                    final[:, s["ee_pos_error"]].reshape(B, -1, 3), dim=2
                ).mean(1)
                # from step 0, a truncation is the guide's exhaustion: the plan's end
                ok = trunc & (base <= criterion.max_base_error) & (
                    frames <= criterion.max_frame_error)  # fmt: skip
                success |= done & ok
                active &= ~done
            if not bool(active.any()):
                break
    return {"eval_traversal_rate": float(success.float().mean()),
            "eval_return": float(ret.mean()),
            "eval_episode_time": float(length.mean()) * env.dt}  # fmt: skip


def train(args: argparse.Namespace) -> list[dict[str, Any]]:
    from rsl_rl.runners import OnPolicyRunner

    from cwbp_gym.evaluate import SuccessCriterion
    from cwbp_gym.vec import G1ConfinedTrackVecEnv
    from cwbp_gym.wrappers.rsl_rl import RslRlBatchedVecEnv

    ex = _example("train_rsl_rl")
    cfg = ex.load_config(ex.DEFAULT_CONFIG, args.set)
    cfg.pop("env", None)
    torch.manual_seed(args.seed)
    env = RslRlBatchedVecEnv(args.env, args.train_envs, device=args.device, seed=args.seed,
                             dataset=args.dataset)  # fmt: skip
    evaluation = G1ConfinedTrackVecEnv(args.testbed, num_envs=args.eval_worlds,
                                       device=args.device, dataset=args.dataset,
                                       seed=10_000)  # fmt: skip
    per_iter = args.train_envs * int(cfg["num_steps_per_env"])
    iterations = max(1, math.ceil(args.total_steps / per_iter))
    runner = OnPolicyRunner(env, copy.deepcopy(cfg), str(args.out), device=args.device)
    rows, done, t0 = [], 0, time.perf_counter()
    train_s = 0.0
    while done < iterations:
        n = min(args.eval_every, iterations - done)
        t = time.perf_counter()
        runner.learn(num_learning_iterations=n, init_at_random_ep_len=done == 0)
        train_s += time.perf_counter() - t
        done += n
        runner.current_learning_iteration += 1
        rep = traversal(evaluation, runner.get_inference_policy(device=args.device),
                        SuccessCriterion())  # fmt: skip
        buf = runner.logger.rewbuffer
        rows.append({"iteration": done, "env_steps": done * per_iter,
                     "wall_s": round(time.perf_counter() - t0, 2),
                     "train_return": float(sum(buf) / len(buf)) if buf else float("nan"),
                     **rep})  # fmt: skip
        print(f"it {done:>5} steps {done * per_iter:>11} train {train_s:8.1f} s "
              f"({done * per_iter / train_s:9.0f}/s) return {rep['eval_return']:8.2f} "
              f"traversal {100 * rep['eval_traversal_rate']:5.1f} %", flush=True)  # fmt: skip
        ex.write_curve(args.out / "curve.csv", rows)
    env.close()
    evaluation.close()
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--env", default="G1ConfinedTrack-Hole-v0")
    ap.add_argument("--dataset", default=None, help="dataset path or name (default: shipped)")
    ap.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096, 8192])
    ap.add_argument("--bench-steps", type=int, default=200, help="policy steps timed")
    ap.add_argument("--train-envs", type=int, default=4096)
    ap.add_argument("--total-steps", type=float, default=2e7, help="training budget")
    ap.add_argument("--eval-every", type=int, default=50, help="iterations between evals")
    ap.add_argument("--eval-worlds", type=int, default=512)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a key of examples/rsl_rl_ppo.toml")  # fmt: skip
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("runs/gpu_vec"))
    args = ap.parse_args(argv)
    import cwbp_gym  # noqa: F401
    from cwbp_gym.wrappers.rsl_rl import testbed_of

    args.testbed = testbed_of(args.env)
    args.out.mkdir(parents=True, exist_ok=True)
    if torch.device(args.device).type == "cuda":
        print(torch.cuda.get_device_name(torch.device(args.device)))
    rows = []
    print(f"{'worlds':>7} {'env steps/s':>12} {'raw steps/s':>12} {'ratio':>6}")
    for n in args.worlds:
        r = throughput(args, n, args.bench_steps)
        rows.append(r)
        print(f"{n:>7} {r['env_steps_per_s']:>12.0f} {r['raw_steps_per_s']:>12.0f} "
              f"{r['ratio']:>6.2f}", flush=True)  # fmt: skip
    with (args.out / "throughput.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    at = {r["worlds"]: r["env_steps_per_s"] for r in rows}
    if 4096 in at:
        hours = 2e8 / at[4096] / 3600
        verdict = "met" if at[4096] >= 1e5 else "not met"
        print(f"target >= 1e5 env steps/s at 4096 worlds: {verdict} ({at[4096]:.0f}/s, "
              f"2e8 steps in {hours:.2f} h of simulation)")  # fmt: skip
    if args.skip_train:
        return
    train(args)
    label = f"rsl-rl, {args.env}, {args.train_envs} worlds"
    _example("plot_learning_curve").plot(args.out / "curve.csv", args.out / "curve.png", label)
    print(f"curve: {args.out / 'curve.csv'}, {args.out / 'curve.png'}")


if __name__ == "__main__":
    main()
