"""Datasets for the envs: the default name, broken files, missing plans; the resampled
reference against the plan."""

from __future__ import annotations

import shutil

import gymnasium as gym
import numpy as np
import pytest

from cwbp_gym.dataset.synthetic import synthetic_layout, synthetic_plan
from cwbp_gym.envs.reference import build_reference
from cwbp_gym.envs.registration import DEFAULT_DATASET, ENV_IDS
from cwbp_gym.errors import DatasetError
from cwbp_gym.robot import END_EFFECTORS
from cwbp_gym.robot.state import pin_to_mj_qpos
from cwbp_gym.scenes import build_scene_model

HOLE = "G1ConfinedTrack-Hole-v0"


def test_default_dataset_is_one_name() -> None:
    for env_id in ENV_IDS:
        assert gym.spec(env_id).kwargs["dataset"] == DEFAULT_DATASET


def test_missing_default_dataset_says_how_to_build_one(monkeypatch, tmp_path) -> None:
    empty = tmp_path / "datasets.toml"
    empty.write_text("")
    monkeypatch.setenv("CWBP_DATASET_REGISTRY", str(empty))
    with pytest.raises(DatasetError, match="cwbp-planner build-dataset") as exc:
        gym.make(HOLE)
    assert DEFAULT_DATASET in str(exc.value) and "dataset=" in str(exc.value)


def test_truncated_dataset_fails_with_dataset_error(dev_dataset, tmp_path) -> None:
    bad = tmp_path / "truncated.h5"
    data = dev_dataset.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="truncated"):
        gym.make(HOLE, dataset=str(bad))
    with pytest.raises(DatasetError):
        gym.make(HOLE, dataset=str(tmp_path / "absent.h5"))


def test_no_plans_for_the_request(dev_dataset, tmp_path) -> None:
    with pytest.raises(DatasetError, match="no feasible plan"):
        gym.make(HOLE, dataset=str(dev_dataset), sequence="tilted_stairs_opposing_hand_foot")
    env = gym.make(HOLE, dataset=str(dev_dataset), sequence="hole_step_on")
    assert {p.sequence for p in env.unwrapped.plans} == {"hole_step_on"}
    copy = tmp_path / "copy.h5"  # another file with the same content loads too
    shutil.copy(dev_dataset, copy)
    assert len(gym.make(HOLE, dataset=str(copy)).unwrapped.plans) == 6


def test_reference_resamples_the_plan() -> None:
    model = build_scene_model("Hole")
    layout = synthetic_layout(27)
    plan = synthetic_plan(seed=0, layout=layout, duration=3.0, rate=30.0)  # knots every 33 ms
    sites = np.arange(6)
    ref = build_reference(
        plan,
        model,
        dt=0.02,
        root=1,
        ee_sites=sites,
        lookahead_steps=(0, 5),
        weight=300.0,
        end_effectors=layout.end_effectors,
    )
    assert ref.n_steps == 150 and ref.qpos.shape == (151, 34)
    for k in (0, 5, 150):  # t = 0, 0.1, 3.0 s fall on knots 0, 3, 90
        np.testing.assert_allclose(ref.qpos[k], pin_to_mj_qpos(plan.q[round(k * 0.02 * 30)]),
                                   atol=1e-12)  # fmt: skip
    k, j = 1, 0  # t = 0.02 s: 60 % of the way from knot 0 to knot 1
    np.testing.assert_allclose(ref.qpos[k, 7:], 0.4 * plan.q[j, 7:] + 0.6 * plan.q[j + 1, 7:])
    np.testing.assert_allclose(np.linalg.norm(ref.qpos[:, 3:7], axis=1), 1.0)
    for e, ee in enumerate(END_EFFECTORS):  # forces held on the knot interval
        np.testing.assert_array_equal(ref.force[k, e], plan.contact_forces[ee][j, :3])
    np.testing.assert_array_equal(ref.active, plan.active_contacts[ref.phase])
    np.testing.assert_array_equal(ref.lookahead[:, 28:32], ref.active[np.minimum(
        np.arange(151) + 5, 150)])  # fmt: skip
    assert np.all(np.diff(ref.progress[:, 0]) > 0) and ref.progress[-1, 0] == 1.0
