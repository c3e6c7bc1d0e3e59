"""Zero-residual traversal and training throughput of the `G1ConfinedTrack-*` envs.

1. **Zero residual** (pure plan replay under the PD, `cwbp_gym.evaluate`): traversal rate,
   falls and tracking errors per env, without and with Table I randomisation and pushes.
2. **Training throughput** [env steps/s] of SB3 PPO (``SubprocVecEnv``) and rsl-rl PPO
   (sync vector env), with the paper's networks (actor [1024, 512, 256], critic
   [2048, 1024, 512]) and small ones ([128, 128]) to show the networks' share: total rate,
   and the rollout rate (env stepping + actor inference, without the PPO update).

``python benchmarks/bench_training.py [--dataset dev.h5] [--episodes 20] [--iterations 3]``
(without ``--dataset`` a development dataset of 4 s standing plans is written to a temp
folder; the shipped plans are longer and move). The machine's other load changes the
rates: run it on an idle machine, and state the cores. On a shared machine keep
``--torch-threads 1``: with two threads on two busy cores a small forward pass was
measured 40x slower (0.5 ms -> 21 ms for actor + critic on 32 envs).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import cwbp_gym  # noqa: F401  (MUJOCO_GL default, ids)
from cwbp_gym.envs.devdata import write_dev_dataset
from cwbp_gym.envs.registration import ENV_IDS
from cwbp_gym.evaluate import evaluate

PAPER = ([1024, 512, 256], [2048, 1024, 512])
SMALL = ([128, 128], [128, 128])
HOLE = "G1ConfinedTrack-Hole-v0"


def zero_residual(dataset: str, episodes: int) -> list[dict[str, Any]]:
    rows = []
    for env_id in ENV_IDS:
        for dr in (False, True):
            r = evaluate(env_id, "zero", episodes=episodes, dr=dr, dataset=dataset, progress=False)
            steps = sum(e["steps"] for e in r["per_episode"])
            rows.append({"env": env_id.split("-")[1], "dr+pushes": "on" if dr else "off",
                         "traversal": f"{r['successes']}/{r['episodes']}",
                         "falls": r["falls"], "ends": r["ends"],
                         "time [s]": f"{r['mean_episode_time']:.2f}"
                                     f"/{r['per_episode'][0]['plan_duration']:.1f}",
                         "base [m]": r["mean_tracking_error"]["base_position"],
                         "joints [rad]": r["mean_tracking_error"]["joint_rms"],
                         "frames [m]": r["mean_tracking_error"]["frames"],
                         "eval steps/s": steps / r["wall_s"]})  # fmt: skip
    return rows


def _timed(obj: Any, name: str, box: list[float]) -> None:
    """Wrap ``obj.name`` to add its wall time to ``box[0]``."""
    fn = getattr(obj, name)

    def wrapper(*a: Any, **k: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            box[0] += time.perf_counter() - t0

    setattr(obj, name, wrapper)


def sb3_rate(dataset: str, nets: tuple, n_envs: int, n_steps: int, iters: int) -> dict:
    import torch
    from stable_baselines3 import PPO

    from cwbp_gym.wrappers import make_sb3_vec_env

    vec = make_sb3_vec_env(HOLE, n_envs, seed=0, dataset=dataset)
    model = PPO("MlpPolicy", vec, n_steps=n_steps, batch_size=256, n_epochs=5, seed=0,
                device="cpu", policy_kwargs={"net_arch": {"pi": nets[0], "vf": nets[1]},
                                             "activation_fn": torch.nn.ELU})  # fmt: skip
    model.learn(n_steps * n_envs)  # warm-up iteration (worker start, allocations)
    update = [0.0]
    _timed(model, "train", update)
    t0 = time.perf_counter()
    model.learn(iters * n_steps * n_envs, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    vec.close()
    return {"steps": iters * n_steps * n_envs, "wall": wall, "update": update[0],
            "setup": f"{n_envs} subproc envs x {n_steps}"}  # fmt: skip


def rsl_rate(dataset: str, nets: tuple, num_envs: int, per_env: int, iters: int) -> dict:
    import copy

    from rsl_rl.runners import OnPolicyRunner

    from cwbp_gym.wrappers import RslRlVecEnv

    cfg = {
        "num_steps_per_env": per_env, "save_interval": 10**9, "obs_groups":
        {"actor": ["policy"], "critic": ["critic"]},
        "algorithm": {"class_name": "PPO", "num_learning_epochs": 5, "num_mini_batches": 4,
                      "learning_rate": 1e-3, "schedule": "adaptive"},
        "actor": {"class_name": "MLPModel", "hidden_dims": nets[0], "activation": "elu",
                  "obs_normalization": True,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 1.0}},
        "critic": {"class_name": "MLPModel", "hidden_dims": nets[1], "activation": "elu",
                   "obs_normalization": True},
    }  # fmt: skip
    env = RslRlVecEnv(HOLE, num_envs, dataset=dataset)
    runner = OnPolicyRunner(env, copy.deepcopy(cfg), None, device="cpu")  # no logs
    runner.learn(1)
    update = [0.0]
    _timed(runner.alg, "update", update)
    t0 = time.perf_counter()
    runner.learn(iters)
    wall = time.perf_counter() - t0
    env.close()
    return {"steps": iters * num_envs * per_env, "wall": wall, "update": update[0],
            "setup": f"{num_envs} sync envs x {per_env}"}  # fmt: skip


def table(rows: list[dict[str, Any]]) -> str:
    def fmt(v: Any) -> str:
        return f"{v:.3f}" if isinstance(v, float) and v < 10 else f"{v:.0f}" if isinstance(
            v, float) else str(v)  # fmt: skip

    cells = [[fmt(v) for v in r.values()] for r in rows]
    heads = list(rows[0])
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    lines = ["| " + " | ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True)) + " |"]
    lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    lines += ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |"
              for r in cells]  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default=None, help="dataset (default: 4 s dev plans)")
    ap.add_argument("--episodes", type=int, default=20, help="zero-residual episodes (20)")
    ap.add_argument("--iterations", type=int, default=3, help="timed PPO iterations (3)")
    ap.add_argument("--torch-threads", type=int, default=1, help="torch CPU threads (1)")
    ap.add_argument("--skip-zero", action="store_true", help="only the training throughput")
    ap.add_argument("--skip-training", action="store_true", help="only the zero residual")
    args = ap.parse_args(argv)
    tmp = tempfile.TemporaryDirectory()
    dataset = args.dataset or str(write_dev_dataset(Path(tmp.name) / "dev.h5", duration=4.0))
    import torch

    torch.set_num_threads(args.torch_threads)
    print(
        f"cores: {os.cpu_count()}, torch threads: {args.torch_threads}, "
        f"load average before: {os.getloadavg()[0]:.2f}"
    )
    if not args.skip_zero:
        print(f"\n## Zero residual, {args.episodes} episodes per row ({dataset})\n")
        print(table(zero_residual(dataset, args.episodes)))
    if not args.skip_training:
        rows = []
        for label, nets in (("paper", PAPER), ("small", SMALL)):
            for lib, fn, a, b in (("SB3", sb3_rate, 2, 512), ("rsl-rl", rsl_rate, 32, 24)):
                r = fn(dataset, nets, a, b, args.iterations)
                rate = r["steps"] / r["wall"]
                rows.append({"library": lib, "networks": label, "rollout": r["setup"],
                             "env steps": r["steps"], "wall [s]": r["wall"],
                             "update share": r["update"] / r["wall"],
                             "steps/s": rate,
                             "rollout steps/s": r["steps"] / (r["wall"] - r["update"]),
                             "2e8 steps [days]": 2e8 / rate / 86400})  # fmt: skip
        print(f"\n## PPO training throughput on {HOLE}, {args.iterations} iterations\n")
        print(table(rows))
        print(f"load average after: {os.getloadavg()[0]:.2f}")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
