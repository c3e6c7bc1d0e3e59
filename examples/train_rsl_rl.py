"""Train the residual tracking policy with rsl-rl's PPO (paper §IV-E).

An `OnPolicyRunner` on the batched env (`cwbp_gym.wrappers.rsl_rl.RslRlBatchedVecEnv`:
all worlds stepped together, by MuJoCo Warp on a GPU or `mujoco.batch` on every CPU core)
with the asymmetric actor-critic of the paper: the actor ([1024, 512, 256], ELU) reads the
noisy ``policy`` observation group, the critic ([2048, 1024, 512]) the clean ``critic``
group with contact forces and locations (``obs_groups = {actor: [policy], critic:
[critic]}``). The configuration is the TOML file ``examples/rsl_rl_ppo.toml``; edit it or
override keys with ``--set``.

    python examples/train_rsl_rl.py --env G1ConfinedTrack-Hole-v0 --num-envs 4096 \
        --device cuda:0 --total-steps 2e8 --out runs/rsl_hole       # the paper's run
    python examples/train_rsl_rl.py --env G1ConfinedTrack-Hole-v0 --dataset dev.h5 \
        --num-envs 64 --device cpu --total-steps 2e5 --seed 0 --out runs/rsl_hole \
        [--eval-every 10 --eval-episodes 6]

``--device`` places both the simulation and the networks: ``cuda:N`` runs MuJoCo Warp
(the ``warp`` extra) on that GPU, ``cpu`` runs `mujoco.batch`. ``env.vectorization =
"sync"`` or ``"async"`` in the TOML file runs single envs in a Gymnasium vector env
instead (`cwbp_gym.wrappers.RslRlVecEnv`).

Writes to ``--out``: ``model_<it>.pt`` checkpoints (every ``save_interval`` iterations and
at the end; `cwbp-gym evaluate --policy` reads them), ``policy.pt`` (TorchScript export),
TensorBoard event files (``tensorboard --logdir OUT``), ``train_config.json`` (the resolved
configuration) and, with ``--eval-every``, ``curve.csv``: every N iterations the
deterministic policy is evaluated with `cwbp_gym.evaluate.evaluate` (full-plan episodes).

The paper's run is 2e8 env steps (4096 envs x 24 steps x 2000 iterations); see
``benchmarks/bench_vec_env.py`` (CPU) and ``benchmarks/gpu_vec_train.py`` (GPU) for rates.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import time
import tomllib
import warnings
from pathlib import Path
from typing import Any

DEFAULT_CONFIG = Path(__file__).with_name("rsl_rl_ppo.toml")
CURVE_FIELDS = ("iteration", "env_steps", "wall_s", "train_return", "eval_return",
                "eval_traversal_rate", "eval_episode_time")  # fmt: skip


def load_config(path: Path, overrides: list[str]) -> dict[str, Any]:
    """The TOML file with ``a.b=value`` overrides (values parsed as TOML, else strings)."""
    cfg = tomllib.loads(path.read_text())
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep:
            raise SystemExit(f"--set expects KEY=VALUE, got {item!r}")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        *parents, leaf = key.split(".")
        node = cfg
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return cfg


def _policy_fn(runner: Any) -> Any:
    """The runner's deterministic actor as ``obs (n,) -> action`` for `evaluate`."""
    import torch
    from tensordict import TensorDict

    # on the training device: `get_inference_policy(device)` moves the training actor itself
    device = runner.device
    actor = runner.get_inference_policy(device=device)

    def act(obs: Any) -> Any:
        td = TensorDict({"policy": torch.as_tensor(obs, device=device)[None]}, batch_size=[1],
                        device=device)  # fmt: skip
        with torch.inference_mode():
            return actor(td)[0].cpu().numpy()

    return act


def train(argv: list[str] | None = None) -> Path:
    """Run the training of the command line ``argv``; returns the last checkpoint."""
    args = parse_args(argv)
    import numpy as np
    import torch
    from rsl_rl.runners import OnPolicyRunner

    from cwbp_gym.evaluate import evaluate

    cfg = load_config(args.config, args.set)
    env_cfg = cfg.pop("env", {})
    if args.num_envs:
        env_cfg["num_envs"] = args.num_envs
    torch.manual_seed(args.seed)
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    dr = bool(env_cfg.get("dr", True))
    env = make_env(args.env, env_cfg, args.device, args.seed, args.dataset, dr)
    per_iter = env.num_envs * int(cfg["num_steps_per_env"])
    iterations = max(1, math.ceil(args.total_steps / per_iter))
    args.out.mkdir(parents=True, exist_ok=True)
    info = {"env_id": args.env, "dataset": str(args.dataset), "seed": args.seed, "env": env_cfg,
            "iterations": iterations, "steps_per_iteration": per_iter}  # fmt: skip
    (args.out / "train_config.json").write_text(json.dumps({**cfg, "cwbp": info}, indent=2))
    runner = OnPolicyRunner(env, copy.deepcopy(cfg), str(args.out), device=args.device)
    chunk = args.eval_every or iterations
    rows, t0, done = [], time.perf_counter(), 0
    while done < iterations:
        n = min(chunk, iterations - done)
        runner.learn(num_learning_iterations=n, init_at_random_ep_len=False)
        done += n
        runner.current_learning_iteration += 1  # the next chunk continues, not repeats
        if args.eval_every:
            rep = evaluate(args.env, _policy_fn(runner), episodes=args.eval_episodes, dr=dr,
                           dataset=args.dataset, seed=10_000, progress=False)  # fmt: skip
            buf = runner.logger.rewbuffer
            rows.append({"iteration": done, "env_steps": done * per_iter,
                         "wall_s": round(time.perf_counter() - t0, 2),
                         "train_return": float(np.mean(buf)) if buf else float("nan"),
                         "eval_return": rep["mean_return"],
                         "eval_traversal_rate": rep["traversal_rate"],
                         "eval_episode_time": rep["mean_episode_time"]})  # fmt: skip
            write_curve(args.out / "curve.csv", rows)
    env.close()
    with warnings.catch_warnings():  # torch 2.13 deprecates torch.jit.script; still works
        warnings.simplefilter("ignore", DeprecationWarning)
        runner.export_policy_to_jit(str(args.out), "policy.pt")
    last = max(args.out.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    wall = time.perf_counter() - t0
    steps = iterations * per_iter
    print(f"{steps} env steps in {wall:.1f} s ({steps / wall:.0f}/s incl. evaluation); last {last}")
    return last


def make_env(env_id: str, env_cfg: dict[str, Any], device: str, seed: int,
             dataset: str | None, dr: bool) -> Any:  # fmt: skip
    """The rsl-rl `VecEnv` of the ``[env]`` table: the batched env on ``device``, or single
    envs in a Gymnasium sync/async vector env (``vectorization``)."""
    from cwbp_gym.wrappers.rsl_rl import RslRlBatchedVecEnv, RslRlVecEnv

    num_envs, mode = int(env_cfg.get("num_envs", 64)), env_cfg.get("vectorization", "batched")
    if mode == "batched":
        return RslRlBatchedVecEnv(env_id, num_envs, device=device, seed=seed, dataset=dataset,
                                  dr=dr)  # fmt: skip
    if mode not in ("sync", "async"):
        raise SystemExit(f"env.vectorization must be batched, sync or async, not {mode!r}")
    return RslRlVecEnv(env_id, num_envs, seed=seed, asynchronous=mode == "async",
                       dataset=dataset, dr=dr)  # fmt: skip


def write_curve(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        w.writeheader()
        w.writerows(rows)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="G1ConfinedTrack-Hole-v0", help="env id")
    ap.add_argument("--dataset", default=None, help="dataset path or name (default: shipped)")
    ap.add_argument("--total-steps", type=float, default=2e8, help="env steps (2e8, the paper)")
    ap.add_argument("--seed", type=int, default=0, help="torch, NumPy and env seed (0)")
    ap.add_argument("--out", type=Path, default=Path("runs/rsl_rl"), help="log/checkpoint dir")
    ap.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="TOML config file")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key, e.g. actor.hidden_dims=[64,64]")  # fmt: skip
    ap.add_argument("--num-envs", type=int, default=0,
                    help="parallel envs (0: env.num_envs of the config)")  # fmt: skip
    ap.add_argument("--device", default="cpu",
                    help="simulation and network device: cpu or cuda:N (cpu)")  # fmt: skip
    ap.add_argument("--torch-threads", type=int, default=0,
                    help="torch CPU threads (0: torch's default; 1 on busy machines)")  # fmt: skip
    ap.add_argument("--eval-every", type=int, default=0,
                    help="evaluate every N iterations into curve.csv (0: never)")  # fmt: skip
    ap.add_argument("--eval-episodes", type=int, default=6, help="episodes per evaluation (6)")
    return ap.parse_args(argv)


if __name__ == "__main__":
    train()
