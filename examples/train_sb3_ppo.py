"""Train the residual tracking policy with Stable-Baselines3 PPO (paper §IV-E).

PPO on `G1ConfinedTrack-*` through `cwbp_gym.wrappers.make_sb3_vec_env` (``SubprocVecEnv``
with ``--n-envs`` workers, or ``DummyVecEnv`` with ``--vec dummy``), with the paper's
network sizes: actor [1024, 512, 256], critic [2048, 1024, 512], ELU.

**SB3 and the asymmetric critic.** SB3's ``ActorCriticPolicy`` gives the actor and the
critic one observation, passed through one features extractor (shared by default;
``share_features_extractor=False`` only duplicates the *same* extractor class), so the
critic cannot see privileged inputs the actor does not. The SB3 wrapper therefore gives
both networks the 454-entry noisy ``policy`` group, and the ``critic`` group (clean state,
contact forces and locations) goes unused: the value net here is symmetric, unlike the
paper's and ``examples/train_rsl_rl.py``'s. An asymmetric critic in SB3 needs a ``Dict``
observation and a custom policy whose actor and critic extractors select different keys
(and then the actor needs the critic keys at deployment, too, to run ``predict``).

    python examples/train_sb3_ppo.py --env G1ConfinedTrack-Hole-v0 --dataset dev.h5 \\
        --total-steps 2e5 --seed 0 --out runs/sb3_hole [--n-envs 2 --n-steps 1024]

Writes to ``--out``: ``model.zip`` (final; `cwbp-gym evaluate --policy` reads it),
``checkpoints/ppo_<steps>_steps.zip`` every ``--checkpoint-every`` env steps,
TensorBoard logs in ``tb/``, ``train_config.json`` and, with ``--eval-every``,
``curve.csv`` (deterministic policy evaluated by `cwbp_gym.evaluate.evaluate`).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import time
from pathlib import Path
from typing import Any

CURVE_FIELDS = ("iteration", "env_steps", "wall_s", "train_return", "eval_return",
                "eval_traversal_rate", "eval_episode_time")  # fmt: skip


def _dims(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


def _curve_callback(args: argparse.Namespace, dr: bool) -> Any:
    """An SB3 callback that evaluates the deterministic policy every ``--eval-every`` steps."""
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback

    from cwbp_gym.evaluate import evaluate

    class Curve(BaseCallback):
        def _on_training_start(self) -> None:
            self.rows, self.t0, self.next = [], time.perf_counter(), args.eval_every

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            if self.num_timesteps < self.next:
                return
            self.next += args.eval_every
            policy = lambda obs: self.model.predict(obs, deterministic=True)[0]  # noqa: E731
            rep = evaluate(args.env, policy, episodes=args.eval_episodes, dr=dr,
                           dataset=args.dataset, seed=10_000, progress=False)  # fmt: skip
            buf = [e["r"] for e in self.model.ep_info_buffer]
            per_iteration = self.model.n_steps * self.model.n_envs
            self.rows.append({"iteration": self.num_timesteps // per_iteration,
                              "env_steps": self.num_timesteps,
                              "wall_s": round(time.perf_counter() - self.t0, 2),
                              "train_return": float(np.mean(buf)) if buf else float("nan"),
                              "eval_return": rep["mean_return"],
                              "eval_traversal_rate": rep["traversal_rate"],
                              "eval_episode_time": rep["mean_episode_time"]})  # fmt: skip
            self.logger.record("eval/traversal_rate", rep["traversal_rate"])
            self.logger.record("eval/mean_return", rep["mean_return"])
            with (args.out / "curve.csv").open("w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
                w.writeheader()
                w.writerows(self.rows)

    return Curve()


def train(argv: list[str] | None = None) -> Path:
    """Run the training of the command line ``argv``; returns the final ``model.zip``."""
    args = parse_args(argv)
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

    from cwbp_gym.wrappers import make_sb3_vec_env

    dr = args.dr == "on"
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    args.out.mkdir(parents=True, exist_ok=True)
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    (args.out / "train_config.json").write_text(json.dumps(settings, indent=2))
    vec = make_sb3_vec_env(args.env, args.n_envs, seed=args.seed, subprocess=args.vec == "subproc",
                           dataset=args.dataset, dr=dr)  # fmt: skip
    model = PPO(
        "MlpPolicy", vec, n_steps=args.n_steps, batch_size=args.batch_size,
        n_epochs=args.n_epochs, learning_rate=args.learning_rate, gamma=0.99, gae_lambda=0.95,
        clip_range=0.2, ent_coef=args.ent_coef, max_grad_norm=1.0, seed=args.seed,
        tensorboard_log=str(args.out / "tb"), device=args.device, verbose=args.verbose,
        policy_kwargs={"net_arch": {"pi": _dims(args.actor), "vf": _dims(args.critic)},
                       "activation_fn": torch.nn.ELU, "log_std_init": math.log(args.init_std)},
    )  # fmt: skip
    every = max(1, args.checkpoint_every // args.n_envs)  # SB3 counts calls, not env steps
    callbacks = [CheckpointCallback(every, str(args.out / "checkpoints"), name_prefix="ppo")]
    if args.eval_every:
        callbacks.append(_curve_callback(args, dr))
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=int(args.total_steps), callback=CallbackList(callbacks),
                    tb_log_name="ppo", progress_bar=False)  # fmt: skip
    finally:
        vec.close()
    wall = time.perf_counter() - t0
    path = args.out / "model.zip"
    model.save(path)
    print(f"{model.num_timesteps} env steps in {wall:.1f} s "
          f"({model.num_timesteps / wall:.0f}/s incl. evaluation); model {path}")  # fmt: skip
    return path


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="G1ConfinedTrack-Hole-v0", help="env id")
    ap.add_argument("--dataset", default=None, help="dataset path or name (default: shipped)")
    ap.add_argument("--total-steps", type=float, default=2e8, help="env steps (2e8, the paper)")
    ap.add_argument("--seed", type=int, default=0, help="seed of PPO and the envs (0)")
    ap.add_argument("--out", type=Path, default=Path("runs/sb3_ppo"), help="output folder")
    ap.add_argument("--n-envs", type=int, default=os.cpu_count() or 1, help="parallel envs")
    ap.add_argument("--vec", choices=("subproc", "dummy"), default="subproc",
                    help="SubprocVecEnv (a process per env) or DummyVecEnv")  # fmt: skip
    ap.add_argument("--dr", choices=("on", "off"), default="on", help="Table I randomisation")
    ap.add_argument("--n-steps", type=int, default=1024, help="rollout steps per env (1024)")
    ap.add_argument("--batch-size", type=int, default=256, help="minibatch size (256)")
    ap.add_argument("--n-epochs", type=int, default=5, help="PPO epochs per rollout (5)")
    ap.add_argument("--learning-rate", type=float, default=3e-4, help="Adam step (3e-4)")
    ap.add_argument("--ent-coef", type=float, default=0.005, help="entropy bonus (0.005)")
    ap.add_argument("--init-std", type=float, default=0.3,
                    help="initial action noise std (0.3; see rsl_rl_ppo.toml)")  # fmt: skip
    ap.add_argument("--actor", default="1024,512,256", help="actor hidden sizes (paper)")
    ap.add_argument("--critic", default="2048,1024,512", help="critic hidden sizes (paper)")
    ap.add_argument("--checkpoint-every", type=int, default=100_000, help="env steps (1e5)")
    ap.add_argument("--eval-every", type=int, default=0,
                    help="evaluate every N env steps into curve.csv (0: never)")  # fmt: skip
    ap.add_argument("--eval-episodes", type=int, default=6, help="episodes per evaluation (6)")
    ap.add_argument("--device", default="cpu", help="torch device (cpu)")
    ap.add_argument("--torch-threads", type=int, default=0,
                    help="torch CPU threads (0: torch's default; 1 on busy machines)")  # fmt: skip
    ap.add_argument("--verbose", type=int, default=1, help="SB3 verbosity (1)")
    return ap.parse_args(argv)


if __name__ == "__main__":
    train()
