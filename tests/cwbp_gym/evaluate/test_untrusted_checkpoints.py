"""Checkpoints from others never run code on opening: a crafted rsl-rl ``.pt`` is refused
before anything in it runs, real checkpoints written by the training examples load as
data and evaluate, TorchScript needs ``trust_checkpoint``, SB3 ``.zip`` files are read
without unpickling."""

from __future__ import annotations

import base64
import importlib.util
import json
import pickle
import zipfile
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from cwbp_gym import cli
from cwbp_gym.evaluate import CheckpointError, evaluate, load_policy

torch = pytest.importorskip("torch")

HOLE = "G1ConfinedTrack-Hole-v0"
EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
N_OBS, N_ACT = 454, 27  # G1ConfinedTrack's policy observation and action sizes


class _CreatesFile:
    """Unpickles as ``open(path, "w")``: the file appears if anything unpickles it."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple:
        return (open, (str(self.path), "w"))


def _example(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"cwbp_example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def runs(eval_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two-iteration rsl-rl and SB3 runs of the examples (tiny networks): their folders."""
    pytest.importorskip("rsl_rl")
    pytest.importorskip("stable_baselines3")
    rsl, sb3 = tmp_path_factory.mktemp("rsl"), tmp_path_factory.mktemp("sb3")
    common = ["--env", HOLE, "--dataset", str(eval_dataset), "--seed", "1", "--total-steps", "32"]
    sets = ["env.num_envs=2", "num_steps_per_env=8", "actor.hidden_dims=[16]",
            "critic.hidden_dims=[16]", "algorithm.num_learning_epochs=1",
            "algorithm.num_mini_batches=1"]  # fmt: skip
    _example("train_rsl_rl").train([*common, "--out", str(rsl),
                                    *[a for s in sets for a in ("--set", s)]])  # fmt: skip
    _example("train_sb3_ppo").train([*common, "--out", str(sb3), "--n-envs", "2", "--vec",
                                     "dummy", "--n-steps", "8", "--batch-size", "8",
                                     "--n-epochs", "1", "--actor", "16", "--critic", "16",
                                     "--verbose", "0"])  # fmt: skip
    return {"rsl": rsl, "sb3": sb3}


def test_crafted_pt_is_refused_and_runs_nothing(tmp_path: Path, eval_dataset, capsys) -> None:
    marker = tmp_path / "created_by_unpickling"
    evil = tmp_path / "model_0.pt"
    torch.save({"actor_state_dict": _CreatesFile(marker)}, evil)
    with pytest.raises(CheckpointError, match=r"model_0\.pt holds more than tensors") as err:
        load_policy(evil, N_OBS, N_ACT)
    assert "--trust-checkpoint" in str(err.value) and "open" in str(err.value)
    code = cli.main(["evaluate", "--env", HOLE, "--policy", str(evil), "--episodes", "1",
                     "--dataset", str(eval_dataset), "--quiet"])  # fmt: skip
    assert code == 2 and "--trust-checkpoint" in capsys.readouterr().err
    assert not marker.exists()


def test_trust_checkpoint_unpickles_what_weights_only_refuses(tmp_path: Path, capsys) -> None:
    sd = {"mlp.0.weight": torch.zeros(8, N_OBS), "mlp.0.bias": torch.zeros(8),
          "mlp.2.weight": torch.zeros(N_ACT, 8), "mlp.2.bias": torch.zeros(N_ACT)}  # fmt: skip
    path = tmp_path / "model_0.pt"
    torch.save({"actor_state_dict": sd, "infos": {"curve": np.zeros(3)}}, path)  # numpy: pickled
    with pytest.raises(CheckpointError, match="trust-checkpoint"):
        load_policy(path, N_OBS, N_ACT)
    act = load_policy(path, N_OBS, N_ACT, trust_checkpoint=True)
    assert np.array_equal(act(np.ones(N_OBS, np.float32)), np.zeros(N_ACT))
    assert "unpickling it in full" in capsys.readouterr().err


def test_rsl_rl_checkpoint_of_the_training_example_loads_and_evaluates(
    runs, eval_dataset, capsys
) -> None:
    model = runs["rsl"] / "model_1.pt"
    assert "actor_state_dict" in torch.load(model, map_location="cpu", weights_only=True)
    rep = evaluate(HOLE, model, episodes=1, dataset=eval_dataset, progress=False)
    assert rep["episodes"] == 1 and rep["policy"] == str(model)
    assert "warning" not in capsys.readouterr().err  # plain data: nothing to warn about
    jit = runs["rsl"] / "policy.pt"
    with pytest.raises(CheckpointError, match=r"policy\.pt is a TorchScript export.*model_<it"):
        load_policy(jit, N_OBS, N_ACT)
    obs = np.random.default_rng(0).normal(size=N_OBS).astype(np.float32)
    trusted = load_policy(jit, N_OBS, N_ACT, trust_checkpoint=True)
    assert np.allclose(trusted(obs), load_policy(model, N_OBS, N_ACT)(obs), atol=1e-5)
    assert "TorchScript, which can run code" in capsys.readouterr().err


def _rewrite_data(src: Path, dst: Path, edit) -> None:
    """A copy of the SB3 zip ``src`` whose ``data`` JSON went through ``edit``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            raw = zin.read(item.filename)
            if item.filename == "data":
                data = json.loads(raw)
                edit(data)
                raw = json.dumps(data).encode()
            zout.writestr(item, raw)


def test_sb3_zip_loads_as_data(runs, tmp_path: Path, capsys) -> None:
    from stable_baselines3 import PPO

    model = runs["sb3"] / "model.zip"
    obs = np.random.default_rng(1).normal(size=(4, N_OBS)).astype(np.float32)
    reference = PPO.load(model, device="cpu")
    act = load_policy(model, N_OBS, N_ACT)
    for o in obs:
        assert np.array_equal(act(o), reference.predict(o, deterministic=True)[0])
    assert "SB3 .zip files can carry pickled code" in capsys.readouterr().err

    marker = tmp_path / "created_by_unpickling"
    payload = base64.b64encode(pickle.dumps(_CreatesFile(marker))).decode()

    def plant(data: dict) -> None:  # every pickled setting would now create the marker
        for value in data.values():
            if isinstance(value, dict) and ":serialized:" in value:
                value[":serialized:"] = payload

    crafted = tmp_path / "crafted.zip"
    _rewrite_data(model, crafted, plant)
    act = load_policy(crafted, N_OBS, N_ACT)
    assert np.array_equal(act(obs[0]), reference.predict(obs[0], deterministic=True)[0])
    assert not marker.exists()

    def custom_class(data: dict) -> None:
        data["policy_kwargs"]["features_extractor_class"] = "<class 'mine.Extractor'>"

    _rewrite_data(model, tmp_path / "custom.zip", custom_class)
    with pytest.raises(CheckpointError, match=r"features_extractor_class.*trust-checkpoint"):
        load_policy(tmp_path / "custom.zip", N_OBS, N_ACT)
