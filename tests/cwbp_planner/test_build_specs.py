"""Job specs: deterministic expansion, hash-derived ids and seeds, plug-in loading."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from cwbp_gym.errors import CwbpError, MissingDependencyError
from cwbp_planner.build.executors import make_executor
from cwbp_planner.build.jobs import (
    DEFAULT_JOB_FN,
    JobSpec,
    Target,
    describe_job_module,
    expand_jobs,
    load_callable,
    resolve_targets,
    stamp,
)

_spec = importlib.util.spec_from_file_location(
    "build_fake_job_specs", Path(__file__).with_name("build_fake_job.py")
)
fake = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fake)
TARGETS = [Target.from_dict(d) for d in fake.TARGETS]
CFG = {"fake": True}


def test_expansion_is_the_full_product_and_deterministic() -> None:
    specs = expand_jobs(TARGETS, trials=3, planner_config=CFG)
    assert len(specs) == 3 * (2 + 1 + 1)  # trials x knee styles per target
    again = expand_jobs(list(reversed(TARGETS)), trials=3, planner_config=CFG)
    assert {s.job_id for s in specs} == {s.job_id for s in again}
    assert len({s.job_id for s in specs}) == len(specs)
    for s in specs:
        (x0, x1), (y0, y1) = next(t.spawn_domain for t in TARGETS if t.sequence == s.sequence)
        assert x0 <= s.initial_base_xy[0] <= x1 and y0 <= s.initial_base_xy[1] <= y1
    by_trial = {}
    for s in specs:  # knee styles of one trial share the initial position
        by_trial.setdefault((s.testbed, s.sequence, s.trial), set()).add(s.initial_base_xy)
    assert all(len(v) == 1 for v in by_trial.values())


def test_ids_and_seeds_follow_the_spec_content() -> None:
    a = expand_jobs(TARGETS, trials=2, planner_config=CFG)
    b = expand_jobs(TARGETS, trials=2, planner_config={"fake": True, "tol": 1e-3})
    assert not {s.job_id for s in a} & {s.job_id for s in b}  # config is part of the spec
    s = a[0]
    assert JobSpec.from_json(s.to_json()) == s and s.spec_hash.startswith(s.job_id)
    assert 0 <= s.seed < 2**63 and s.seed != a[1].seed
    other = expand_jobs(TARGETS, trials=2, planner_config=CFG, sample_seed=1)
    assert other[0].initial_base_xy != s.initial_base_xy


def test_random_knee_mode_assigns_one_style_per_position() -> None:
    specs = expand_jobs(TARGETS[:1], trials=8, planner_config=CFG, knee_mode="random")
    assert len(specs) == 8 and {s.knee_style for s in specs} <= {"in", "out"}


def test_stamp_overrides_provenance() -> None:
    spec = expand_jobs(TARGETS, trials=1, planner_config=CFG)[0]
    plan = fake.run_job(spec)
    stamped = stamp(plan, spec)
    assert (stamped.job_id, stamped.seed, stamped.testbed) == (spec.job_id, spec.seed, "Hole")
    assert stamped.job_spec == spec.to_json()


def test_plugin_loading_errors_are_clear() -> None:
    if importlib.util.find_spec("cwbp_planner.pipeline") is None:  # until the planner lands
        with pytest.raises(CwbpError, match="has not been written yet"):
            load_callable(DEFAULT_JOB_FN)
    with pytest.raises(CwbpError, match="must look like"):
        load_callable("no_colon")
    with pytest.raises(CwbpError, match="has no function"):
        load_callable(f"{fake.__file__}:nope")
    assert describe_job_module(fake.FAKE_JOB).robot_model_hash == "fake-robot"


def test_targets_resolution(tmp_path: Path) -> None:
    import json

    path = tmp_path / "t.json"
    path.write_text(json.dumps(fake.TARGETS))
    assert len(resolve_targets(["TiltedStairs"], path)) == 1
    with pytest.raises(CwbpError, match="unknown testbed"):
        resolve_targets(["Atlantis"], path)
    from cwbp_gym.registry import list_sequences

    registry = resolve_targets(None, None)  # no file: every sequence of the registry
    assert sorted(t.sequence for t in registry) == sorted(list_sequences())


def test_ray_executor_needs_ray() -> None:
    if importlib.util.find_spec("ray") is not None:
        pytest.skip("ray is installed")
    with pytest.raises(MissingDependencyError, match=r"cwbp\[ray\]"):
        make_executor("ray", workers=1, job_timeout=None, max_retries=0)


def test_warm_start_is_part_of_the_id_only_when_set() -> None:
    import dataclasses
    import json

    from cwbp_planner.build.jobs import split_warm_start, warm_start_ref

    spec = expand_jobs(TARGETS, trials=1, planner_config=CFG)[0]
    assert "warm_start" not in json.loads(spec.to_json())  # ids from before the field
    warm = dataclasses.replace(spec, warm_start=warm_start_ref("cwbp-g1-v11", "0123abcd"))
    assert warm.job_id != spec.job_id
    assert JobSpec.from_json(warm.to_json()) == warm
    assert JobSpec.from_json(spec.to_json()) == spec
    assert split_warm_start(warm.warm_start) == ("cwbp-g1-v11", ("0123abcd",))
    several = warm_start_ref("cwbp-g1-v11", ["0123abcd", "4567ef01"])
    assert split_warm_start(several) == ("cwbp-g1-v11", ("0123abcd", "4567ef01"))
    assert dataclasses.replace(spec, warm_start=several).job_id != warm.job_id
    for bad in ("cwbp-g1-v11", "cwbp-g1-v11#", "cwbp-g1-v11#0123abcd,"):
        with pytest.raises(CwbpError, match="DATASET#JOB_ID"):
            split_warm_start(bad)
    with pytest.raises(CwbpError, match="names no dataset"):
        split_warm_start("#0123abcd")
    # warm_only is another job than the warm start with its fallback, and needs a source.
    assert "warm_only" not in json.loads(warm.to_json())
    only = dataclasses.replace(warm, warm_only=True)
    assert json.loads(only.to_json())["warm_only"] is True
    assert only.job_id not in (warm.job_id, spec.job_id)
    assert JobSpec.from_json(only.to_json()) == only
    with pytest.raises(CwbpError, match="warm_only without a warm_start"):
        dataclasses.replace(spec, warm_only=True)


def test_warm_starts_take_the_closest_plan_at_another_spawn(tmp_path: Path) -> None:
    """Each job starts from the nearest feasible plan of its sequence and knee style, never
    from a plan at its own spawn; a job with none is refused by name."""
    import dataclasses

    import numpy as np

    from cwbp_gym.dataset import load_dataset
    from cwbp_planner.build.jobs import assign_warm_starts, split_warm_start

    plans = load_dataset("cwbp-g1-v11", sequence="hole_step_over").plans
    mine = plans[0]
    spec = JobSpec.from_json(mine.job_spec)
    (got,) = assign_warm_starts([spec], "cwbp-g1-v11", candidates=1)
    dataset, (job_id,) = split_warm_start(got.warm_start)
    assert dataset == "cwbp-g1-v11" and job_id != mine.job_id
    dist = {p.job_id: np.linalg.norm(p.initial_base_xy - mine.initial_base_xy) for p in plans}
    others = sorted((d, j) for j, d in dist.items() if j != mine.job_id)
    assert job_id == others[0][1]
    # The default: the WARM_CANDIDATES closest, closest first.
    from cwbp_planner.build.jobs import WARM_CANDIDATES

    (got,) = assign_warm_starts([spec], "cwbp-g1-v11")
    assert split_warm_start(got.warm_start)[1] == tuple(j for _, j in others[:WARM_CANDIDATES])
    with pytest.raises(CwbpError, match="candidates must be >= 1"):
        assign_warm_starts([spec], "cwbp-g1-v11", candidates=0)
    # The same job with fewer sources from the same dataset, warm_only kept or replaced.
    from cwbp_planner.build.jobs import reassign_warm_start

    only = dataclasses.replace(got, warm_only=True)
    one = reassign_warm_start(only, candidates=1)
    assert split_warm_start(one.warm_start) == ("cwbp-g1-v11", (others[0][1],))
    assert one.warm_only and not reassign_warm_start(only, warm_only=False).warm_only
    assert reassign_warm_start(one) == dataclasses.replace(got, warm_only=True)
    other = dataclasses.replace(spec, knee_style="no-such-style")
    with pytest.raises(CwbpError, match=r"no feasible dynamic plan.*no-such-style"):
        assign_warm_starts([other], "cwbp-g1-v11")
