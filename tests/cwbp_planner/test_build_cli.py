"""`cwbp-planner` subcommands: build-dataset (serial), info, validate, merge."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import h5py
import pytest

from cwbp_gym.dataset import load_dataset, read_index, read_meta, sidecar_path, write_dataset
from cwbp_planner.cli import build_parser, main

_spec = importlib.util.spec_from_file_location(
    "build_fake_job_cli", Path(__file__).with_name("build_fake_job.py")
)
fake = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fake)


@pytest.fixture(autouse=True)
def _env(monkeypatch, tmp_path: Path) -> None:
    fake.clean_env(monkeypatch, tmp_path / "markers")


def build(tmp_path: Path, name: str, trials: int, *extra: str) -> Path:
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps(fake.TARGETS))
    out = tmp_path / f"{name}.h5"
    rc = main(
        [
            "build-dataset",
            "--targets",
            str(targets),
            "--trials",
            str(trials),
            "--out",
            str(out),
            "--executor",
            "serial",
            "--job-fn",
            fake.FAKE_JOB,
            "--no-progress",
            *extra,
        ]
    )
    assert rc == 0
    return out


def test_every_subcommand_has_help() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"build-dataset", "validate", "info", "merge"} <= set(sub.choices)
    for p in sub.choices.values():
        assert all(a.help for a in p._actions if a.dest not in ("help",)), p.prog


def test_build_writes_provenance(tmp_path: Path) -> None:
    out = build(tmp_path, "prov-v1", 1, "--testbeds", "Hole")
    meta = read_meta(out, verify=True)
    assert meta.name == "prov-v1" and meta.robot_model_hash == "fake-robot"
    assert meta.testbed_hashes == {"Hole": "1" * 64}
    assert set(meta.sequence_hashes) == {"Hole/step_over", "Hole/step_on"}
    assert meta.planner_config["fake"] is True and meta.git_revision
    assert set(read_index(out)["testbed"]) == {"Hole"}


def test_info_table(tmp_path: Path, capsys) -> None:
    out = build(tmp_path, "info-v1", 2)
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "info-v1" in text and "TiltedStairs" in text and "solve [s]" in text
    assert text.count("step_over") == 1


def test_validate_passes_good_files_and_flags_bad_ones(tmp_path: Path, capsys) -> None:
    out = build(tmp_path, "val-v1", 1)
    assert main(["validate", str(out)]) == 0
    assert "OK (4 plans checked, 0 problems)" in capsys.readouterr().out
    ds = load_dataset(out, feasible=None)
    plan = ds[0]
    lying = dataclasses.replace(
        plan, feasibility=dataclasses.replace(plan.feasibility, joint_limit_violation=0.5)
    )
    bad = write_dataset(tmp_path / "bad-v1.h5", ds.meta, [lying])
    assert main(["validate", str(bad)]) == 1
    assert "joint_limit_violation stored 0.5, recomputed 0" in capsys.readouterr().out
    sidecar_path(out).unlink()
    assert main(["validate", str(out)]) == 1
    with h5py.File(out, "r+") as f:
        f.attrs["schema_version"] = 7
    assert main(["validate", str(out)]) == 1
    assert "schema version 7 is newer" in capsys.readouterr().out


def test_validate_uses_a_dynamics_hook(tmp_path: Path, capsys) -> None:
    out = build(tmp_path, "hook-v1", 1, "--testbeds", "TiltedStairs")
    ds = load_dataset(out, feasible=None)
    dyn = [dataclasses.replace(p, plan_kind="dynamic") for p in ds]
    path = write_dataset(tmp_path / "dyn-v1.h5", ds.meta, dyn)
    hook = tmp_path / "hook.py"
    hook.write_text("def dynamics_defect(plan, meta):\n    return 1.0\n")
    assert main(["validate", str(path), "--dynamics-hook", f"{hook}:dynamics_defect"]) == 1
    assert "dynamics_defect stored" in capsys.readouterr().out


def test_merge_dedupes_and_refuses_other_robots(tmp_path: Path, monkeypatch, capsys) -> None:
    a = build(tmp_path, "team-a-v1", 2)
    b = build(tmp_path, "team-b-v1", 3)
    merged = tmp_path / "all-v1.h5"
    assert main(["merge", str(a), str(b), "-o", str(merged)]) == 0
    ids = list(read_index(merged, verify=True)["job_id"])
    assert len(ids) == len(set(ids)) == len(read_index(b))  # a is a subset of b
    assert f"{len(read_index(a))} duplicates dropped" in capsys.readouterr().out
    assert [m["name"] for m in read_meta(merged).extra["merged_from"]] == ["team-a-v1", "team-b-v1"]
    monkeypatch.setenv("CWBP_FAKE_ROBOT_HASH", "other-robot")
    c = build(tmp_path, "team-c-v1", 1)
    assert main(["merge", str(a), str(c), "-o", str(tmp_path / "no-v1.h5")]) == 2
    err = capsys.readouterr().err
    assert "conflicting robot model hashes" in err and "other-robot" in err
    assert not (tmp_path / "no-v1.h5").exists()


def test_clear_errors_for_bad_input(tmp_path: Path, capsys) -> None:
    assert main(["info", str(tmp_path / "missing.h5")]) == 2
    assert "no such dataset file" in capsys.readouterr().err
    targets = tmp_path / "t.json"
    targets.write_text("[]")
    rc = main(
        [
            "build-dataset",
            "--targets",
            str(targets),
            "--out",
            str(tmp_path / "x-v1.h5"),
            "--executor",
            "serial",
            "--job-fn",
            "cwbp_planner.no_such_module:run_job",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "no_such_module" in err and "Traceback" not in err


def test_build_names_the_dataset_from_any_stem(tmp_path: Path, capsys) -> None:
    out = build(tmp_path, "narrow", 1, "--testbeds", "TiltedStairs")
    assert read_meta(out).name == "narrow-v1"
    assert (
        "note: 'narrow.h5' is not named like a dataset id (name-vN): the dataset is named "
        "'narrow-v1'; pass --name to choose another" in capsys.readouterr().out
    )
    out = build(tmp_path, "Narrow Plans", 1, "--testbeds", "TiltedStairs", "--name", "np-v3")
    assert read_meta(out).name == "np-v3" and "note:" not in capsys.readouterr().out


def _user_registry(tmp_path: Path, monkeypatch) -> Path:
    spec = importlib.util.spec_from_file_location(
        "user_registry_cli", Path(__file__).parents[1] / "cwbp_gym/registry/user_registry.py"
    )
    user = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(user)
    root = user.make_user_registry(tmp_path / "registry")
    monkeypatch.setenv("CWBP_REGISTRY", str(root))
    return root


def _registry_build(tmp_path: Path, *extra: str) -> int:
    out = ["--out", str(tmp_path / "user-v1.h5"), "--overwrite"]
    args = ["--executor", "serial", "--job-fn", fake.FAKE_JOB, "--no-progress", "--trials", "1"]
    return main(["build-dataset", *out, *args, *extra])


def test_build_plans_a_user_testbed_despite_a_broken_file(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    root = _user_registry(tmp_path, monkeypatch)
    broken = root / "sequences" / "broken_step.toml"
    broken.write_text('name = "broken_step"\ntestbed = "Hole"\n[phases\n')
    with pytest.warns(UserWarning, match=rf"{broken}: not valid TOML .*\(skipped\)"):
        assert _registry_build(tmp_path, "--testbeds", "Narrow") == 0
    index = read_index(tmp_path / "user-v1.h5")
    assert set(index["testbed"]) == {"Narrow"} and set(index["sequence"]) == {"narrow_step_over"}
    assert _registry_build(tmp_path) == 2  # every testbed: the broken file is needed
    err = capsys.readouterr().err
    assert f"{broken}: not valid TOML" in err and "pass --testbeds" in err
    text = (root / "sequences" / "narrow_step_over.toml").read_text()
    broken.write_text(
        text.replace("narrow_step_over", "broken_step").replace('"Narrow"', '"Narow"')
    )
    assert _registry_build(tmp_path, "--testbeds", "Narow") == 2
    assert "unknown testbed(s) ['Narow']; valid: ['Hole', 'Narrow'," in capsys.readouterr().err
    assert _registry_build(tmp_path) == 2
    assert (
        f"{broken}: [testbed] unknown testbed 'Narow'; valid: ['Hole', 'Narrow', "
        "'ObstructedHole', 'TiltedStairs'] (did you mean 'Narrow'?)" in capsys.readouterr().err
    )


def test_set_overrides_a_planner_setting_in_every_spec_and_the_meta(tmp_path: Path) -> None:
    out = build(tmp_path, "set-v1", 1, "--testbeds", "Hole", "--set", "duration_s=2.5")
    assert read_meta(out).planner_config["duration_s"] == 2.5
    specs = [json.loads(p.job_spec) for p in load_dataset(out, feasible=None).plans]
    assert specs and all(s["planner_config"]["duration_s"] == 2.5 for s in specs)
    # The job ids change with the setting: the same jobs at the default are other plans.
    plain = build(tmp_path, "plain-v1", 1, "--testbeds", "Hole")
    assert not set(read_index(out)["job_id"]) & set(read_index(plain)["job_id"])


def test_a_testbeds_own_settings_go_into_its_specs_and_set_goes_over_them(
    tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.setenv("CWBP_FAKE_STAIRS_SETTINGS", json.dumps({"rate_hz": 10.0}))
    out = build(tmp_path, "own-v1", 1)
    plans = load_dataset(out, feasible=None).plans
    rates = {p.testbed: json.loads(p.job_spec)["planner_config"]["rate_hz"] for p in plans}
    assert rates == {"Hole": 20.0, "TiltedStairs": 10.0}
    # The job ran with its spec's settings: 3 s at 10 Hz, at 20 Hz elsewhere.
    assert {p.testbed: len(p.t) for p in plans} == {"Hole": 61, "TiltedStairs": 31}
    meta = read_meta(out)
    assert meta.planner_config["rate_hz"] == 20.0
    assert meta.extra["testbed_settings"] == {"TiltedStairs": {"rate_hz": 10.0}}
    # --set is the user's word: it goes over the testbed's own settings too.
    over = build(tmp_path, "over-v1", 1, "--set", "rate_hz=25")
    plans = load_dataset(over, feasible=None).plans
    assert {json.loads(p.job_spec)["planner_config"]["rate_hz"] for p in plans} == {25.0}
    # A build without the testbed records none.
    hole = build(tmp_path, "hole-v1", 1, "--testbeds", "Hole")
    assert "testbed_settings" not in read_meta(hole).extra


def test_a_testbeds_bad_setting_is_named_before_any_job(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.setenv("CWBP_FAKE_STAIRS_SETTINGS", json.dumps({"rate": 10.0}))
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps(fake.TARGETS))
    argv = ["build-dataset", "--targets", str(targets), "--out", str(tmp_path / "x-v1.h5")]
    assert main([*argv, "--executor", "serial", "--job-fn", fake.FAKE_JOB]) != 0
    err = capsys.readouterr().err
    assert "testbed 'TiltedStairs': the planner configuration has no 'rate'" in err
    assert "did you mean 'rate_hz'?" in err
    assert not (tmp_path / "x-v1.h5").exists()


@pytest.mark.parametrize(
    ("item", "why"),
    [
        ("duration=2", "has no 'duration'"),
        ("duration_s=fast", "duration_s is float"),
        ("fake=1", "fake is bool"),
        ("nokey", "expected KEY=VALUE"),
    ],
)
def test_set_names_a_bad_setting(tmp_path: Path, capsys, item: str, why: str) -> None:
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps(fake.TARGETS))
    argv = ["build-dataset", "--targets", str(targets), "--out", str(tmp_path / "x-v1.h5")]
    rc = main([*argv, "--executor", "serial", "--job-fn", fake.FAKE_JOB, "--set", item])
    assert rc != 0
    assert why in capsys.readouterr().err
    assert not (tmp_path / "x-v1.h5").exists()


def test_build_dataset_warm_start_names_each_jobs_closest_source(tmp_path: Path, capsys) -> None:
    """``--warm-start`` gives every job spec the closest plan of its sequence at another
    spawn (the plug-in decides what to do with it); the ids are new jobs."""
    import numpy as np

    from cwbp_planner.build.jobs import WARM_CANDIDATES, split_warm_start

    src = build(tmp_path, "src", 6)
    warm = build(tmp_path, "warm", 2, "--sample-seed", "1", "--warm-start", str(src))
    sources = {p.job_id: p for p in load_dataset(src, feasible=None).plans}
    plans = load_dataset(warm, feasible=None).plans
    assert plans and not set(sources) & {p.job_id for p in plans}
    for p in plans:
        dataset, job_ids = split_warm_start(json.loads(p.job_spec)["warm_start"])
        assert Path(dataset) == src.resolve()
        pool = [
            q
            for q in sources.values()
            if (q.sequence, q.knee_style) == (p.sequence, p.knee_style) and q.feasibility.feasible
        ]
        dist = {q.job_id: np.linalg.norm(q.initial_base_xy - p.initial_base_xy) for q in pool}
        want = sorted((d, j) for j, d in dist.items() if d > 1e-3)[:WARM_CANDIDATES]
        assert job_ids == tuple(j for _, j in want)  # the closest, closest first
    with pytest.raises(AssertionError):  # build() asserts the exit status 0
        build(tmp_path, "bad", 1, "--warm-start", str(tmp_path / "no-such.h5"))
    assert "no-such.h5: no such dataset file" in capsys.readouterr().err
    assert not (tmp_path / "bad.h5").exists()
    # --warm-only: the same sources, recorded in specs that are other jobs.
    only = build(tmp_path, "only", 2, "--sample-seed", "1", "--warm-start", str(src), "--warm-only")
    only_plans = load_dataset(only, feasible=None).plans
    assert {p.job_id for p in only_plans}.isdisjoint(p.job_id for p in plans)
    for p in only_plans:
        spec = json.loads(p.job_spec)
        assert spec["warm_only"] is True and split_warm_start(spec["warm_start"])[0]
    one = build(tmp_path, "one", 2, "--sample-seed", "1", "--warm-start", str(src),
                "--warm-candidates", "1")  # fmt: skip
    for p in load_dataset(one, feasible=None).plans:
        assert len(split_warm_start(json.loads(p.job_spec)["warm_start"])[1]) == 1
    for flag in (["--warm-only"], ["--warm-candidates", "2"]):
        with pytest.raises(AssertionError):
            build(tmp_path, "bad", 1, *flag)
        assert "need --warm-start" in capsys.readouterr().err
    assert not (tmp_path / "bad.h5").exists()
