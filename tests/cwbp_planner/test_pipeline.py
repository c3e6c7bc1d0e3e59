"""Pipeline glue: Table I configurations, Stage-3 inputs from the registry, the linear
baseline guide, build targets, benchmark tables; one full plan (slow)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("crocoddyl")
pytest.importorskip("casadi")

import coal

from cwbp_gym.errors import CwbpError
from cwbp_gym.registry import list_sequences, load_sequence, load_testbed
from cwbp_planner import pipeline
from cwbp_planner.build.jobs import registry_targets
from cwbp_planner.pipeline import baselines, benchmark
from cwbp_planner.stage3 import polish
from cwbp_planner.stage3 import testbed as stage3_testbed


def test_configs_cover_table1_and_unknown_names_are_refused():
    import dataclasses

    assert set(pipeline.PIPELINE_CONFIGS) == {
        "full",
        "no-knee",
        "lin-interp",
        "no-stage2",
        "no-dyn-pass",
    }
    assert not pipeline.pipeline_config("no-knee").guide.use_knees
    assert not pipeline.pipeline_config("no-stage2").guide.stage2
    assert not pipeline.pipeline_config("no-dyn-pass").stage3.dynamic_pass
    with pytest.raises(CwbpError, match="valid"):
        pipeline.pipeline_config("fastest")
    # Every configuration plans Stage 3 with the shipped settings (the config's
    # defaults), up to its ablation.
    from cwbp_planner.stage3 import Stage3Config

    full = pipeline.pipeline_config("full").stage3
    assert full == Stage3Config()
    for cfg in pipeline.PIPELINE_CONFIGS.values():
        assert dataclasses.replace(cfg.stage3, dynamic_pass=True) == full


def test_job_config_round_trips_and_unknown_keys_are_refused(monkeypatch):
    """`run_job` plans with the whole configuration of its spec, not just its name."""
    import json

    from cwbp_planner.build.jobs import expand_jobs, registry_targets
    from cwbp_planner.pipeline import job

    for cfg in pipeline.PIPELINE_CONFIGS.values():
        assert pipeline.PipelineConfig.from_dict(cfg.to_dict()) == cfg
    d = pipeline.pipeline_config("full").to_dict()
    d["stage3"]["max_iter_pass1"] = 7
    target = [t for t in registry_targets() if t.sequence == "hole_step_over"]
    (spec,) = expand_jobs(target, trials=1, planner_config=d)
    seen = {}
    monkeypatch.setattr(job, "plan", lambda *a, spec=None, **kw: seen.update(cfg=a[4], spec=spec))
    with pytest.raises(AttributeError):  # the fake plan returns None: no `.plan`
        job.run_job(spec)
    assert seen["cfg"].stage3.max_iter_pass1 == 7 and seen["spec"] is spec
    d["stage3"]["max_iter_pass_1"] = d["stage3"].pop("max_iter_pass1")
    with pytest.raises(CwbpError, match=r"max_iter_pass_1.*did you mean 'max_iter_pass1'"):
        pipeline.PipelineConfig.from_dict(json.loads(json.dumps(d)))


def test_a_plan_made_outside_the_build_has_the_builds_job_id():
    """`plan` gives a plan the id ``build-dataset`` gives the same job, also when the
    guides fail (no placeholder ids)."""
    import importlib

    from cwbp_gym.errors import PlanInfeasible
    from cwbp_planner.build.jobs import JobSpec, expand_jobs, registry_targets

    plan_module = importlib.import_module("cwbp_planner.pipeline.plan")

    cfg = pipeline.pipeline_config("full")
    target = [t for t in registry_targets() if t.sequence == "hole_step_over"]
    (built,) = expand_jobs(target, trials=1, planner_config=cfg.to_dict())
    seq = load_sequence("hole_step_over")
    tb = load_testbed(seq.testbed)
    ours = pipeline.job_spec(tb, seq, built.initial_base_xy, cfg)
    assert ours == built and isinstance(ours, JobSpec)

    def no_guide(*_):
        raise PlanInfeasible("no guide")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plan_module, "build_guide", no_guide)
        result = pipeline.plan(tb, seq, built.initial_base_xy, None, cfg)
    assert result.report is None and not result.plan.feasibility.feasible
    assert result.plan.job_id == built.job_id and result.plan.seed == built.seed


def test_violation_orders_plans_and_gates_the_polish():
    import dataclasses

    from cwbp_planner.stage3 import Stage3Config
    from cwbp_planner.stage3.feasibility import FeasibilityReport

    def report(**kw) -> FeasibilityReport:
        base = dict(
            feasible=False,
            reason="x",
            dynamics_defect=0.0,
            max_penetration=0.0,
            joint_position_violation=0.0,
            joint_velocity_violation=0.0,
            torque_violation=0.0,
            cone_violation=0.0,
        )
        return FeasibilityReport(**{**base, **kw})

    ok = dataclasses.replace(report(), feasible=True)
    deep, shallow = report(max_penetration=0.08), report(max_penetration=0.03)
    gappy = report(dynamics_defect=0.5)  # 500x its tolerance: worse than 8 cm deep
    order = sorted([gappy, deep, ok, shallow], key=polish.violation)
    assert [id(r) for r in order] == [id(r) for r in (ok, shallow, deep, gappy)]

    # The polish takes near misses and collision-free plans with gaps, not deep ones.
    s3 = Stage3Config()
    near = report(dynamics_defect=5e-3, joint_position_violation=2e-3)
    deep_and_gappy = report(dynamics_defect=0.5, max_penetration=0.08)
    assert [polish.wants_polish(r, s3) for r in (ok, near, gappy, deep_and_gappy)] == [
        False,
        True,
        True,
        False,
    ]
    assert polish.wants_polish(shallow, s3)  # 1.2x the accepted penetration
    # Gappy and up to twice the accepted penetration deep: polished (the polish holds
    # its pairs to the accepted penetration); deeper: not.
    assert polish.wants_polish(report(dynamics_defect=0.4, max_penetration=0.04), s3)
    assert not polish.wants_polish(report(dynamics_defect=0.4, max_penetration=0.06), s3)
    assert not polish.wants_polish(report(max_penetration=0.3), s3)  # 12x
    assert not polish.wants_polish(near, dataclasses.replace(s3, polish_iters=0))


def test_stage3_phases_follow_the_sequence_and_move_start_contacts_with_the_spawn():
    seq = load_sequence("hole_step_over")
    tb = load_testbed(seq.testbed)
    shift = np.array([0.03, -0.02, 0.0])
    phases = stage3_testbed.stage3_phases(tb, seq, shift)
    assert [p.duration for p in phases] == [p.duration for p in seq.phases]
    for p, ref in zip(phases, seq.phases, strict=True):
        for c, r in zip(p.contacts, ref.contacts, strict=True):
            expected = np.asarray(r.position) + (shift if r.from_start else 0.0)
            np.testing.assert_allclose(c.position, expected)
            np.testing.assert_allclose(c.rotation[:, 2], r.normal)  # z axis = normal


@pytest.mark.parametrize("testbed", ["Hole", "ObstructedHole", "TiltedStairs"])
def test_environment_obstacles_match_the_registry_geometry(testbed):
    tb = load_testbed(testbed)
    request = coal.DistanceRequest()
    request.enable_signed_distance = True
    probe = coal.Sphere(1e-3)
    for obs, env in zip(tb.obstacles, stage3_testbed.environment_obstacles(tb), strict=True):
        centre = np.asarray(obs.vertices).mean(axis=0)  # inside the convex obstacle
        res = coal.DistanceResult()
        coal.distance(
            env.shape, coal.Transform3s(), probe, coal.Transform3s(np.eye(3), centre), request, res
        )
        assert res.min_distance < 0.0
        outside = centre + 0.5 * np.asarray(obs.A)[0]  # beyond one face
        depth = float(np.max(np.asarray(obs.A) @ outside - np.asarray(obs.b)))
        res = coal.DistanceResult()
        coal.distance(
            env.shape, coal.Transform3s(), probe, coal.Transform3s(np.eye(3), outside), request, res
        )
        assert res.min_distance >= depth - 1e-3 - 1e-6  # at least the halfspace distance


def test_linear_guide_reaches_every_contact_target_at_phase_ends():
    seq = load_sequence("obstructed_left_step")
    tb = load_testbed(seq.testbed)
    guide = baselines.linear_guide(tb, seq, tb.start.base_xy)
    ends = np.cumsum([p.duration for p in seq.phases])
    for i, phase in enumerate(seq.phases[1:], start=1):
        for c in phase.contacts:
            if not c.from_start:
                np.testing.assert_allclose(
                    guide.evaluate(c.frame, ends[i - 1])[0], c.position, atol=1e-9
                )


def test_registry_targets_cover_every_sequence_with_its_spawn_domain():
    targets = registry_targets()
    assert sorted(t.sequence for t in targets) == sorted(list_sequences())
    for t in targets:
        tb = load_testbed(t.testbed)
        assert t.spawn_domain == (tuple(tb.spawn.x), tuple(tb.spawn.y))
        assert len(t.testbed_hash) == 64


def test_benchmark_cells_and_table_layout():
    trials = [
        benchmark.Trial(
            config="full", sequence="s", base_xy=(0, 0), feasible=ok, reason="", solve_time=t
        )
        for ok, t in [(True, 10.0), (True, 14.0), (False, 99.0)]
    ]
    assert benchmark.cell(trials) == "2/3 (12 (3))"
    assert benchmark.cell(trials[2:]) == "0/1"
    assert benchmark.cell([]) == "–"
    table = benchmark.markdown_table(trials, ["full"], ["s"])
    assert "| full (here) | 2/3 (12 (3)) |" in table and "| full (paper) |" in table


def test_warm_started_trials_are_their_own_row_beside_the_papers_from_scratch(tmp_path):
    import dataclasses

    seq = "hole_step_on"
    scratch = benchmark.Trial(
        config="full", sequence=seq, base_xy=(0, 0), feasible=True, reason="", solve_time=200.0
    )
    warm = dataclasses.replace(scratch, config="full" + benchmark.WARM_SUFFIX, solve_time=30.0)
    benchmark.write_tables([warm, scratch], tmp_path)
    md = (tmp_path / "table1.md").read_text()
    paper = benchmark.PAPER_TABLE1["full"][seq]
    lines = md.splitlines()
    assert lines.index("| full (here) | 1/1 (200) |") < lines.index(
        "| full+warm (here) | 1/1 (30) |"
    )
    assert lines.count(f"| full (paper) | {paper} |") == 1  # the paper planned from scratch
    assert not any(line.startswith("| full+warm (paper)") for line in lines)
    assert "| full+warm | 1/1 | 1 | 30 | 30 | 30 |" in lines


@pytest.mark.slow
def test_full_pipeline_plans_obstructed_left_step_feasibly():
    result = pipeline.plan("ObstructedHole", "obstructed_left_step", (0.0, 0.0), None, "full")
    assert result.plan.feasibility.feasible, result.plan.feasibility.reason
    assert {"stage1", "stage2", "stage3"} <= set(result.plan.solve_times)


def test_benchmark_resume_keeps_earlier_trials_and_plans_only_the_rest(tmp_path, monkeypatch):
    calls = []

    def fake_trial(config, sequence, base_xy):
        calls.append((config, sequence))
        return benchmark.Trial(
            config=config,
            sequence=sequence,
            base_xy=tuple(base_xy),
            feasible=config == "full",
            reason="",
            solve_time=1.0,
        )

    monkeypatch.setattr(benchmark, "run_trial", fake_trial)
    monkeypatch.setattr(benchmark, "margin_plot", lambda trials, out: None)
    kw = dict(testbeds=None, sequences=["hole_step_over"], out=tmp_path, progress=False)
    benchmark.run_benchmark(trials=1, configs=["no-stage2"], **kw)
    assert calls == [("no-stage2", "hole_step_over")]
    calls.clear()
    results = benchmark.run_benchmark(trials=2, configs=["full", "no-stage2"], resume=True, **kw)
    # The earlier no-stage2 trial (first spawn) is kept; three new trials are planned.
    assert len(calls) == 3 and len(results) == 4
    table = (tmp_path / "table1.md").read_text()
    assert "| full (here) | 2/2 (1 (0)) |" in table and "| no-stage2 (here) | 0/2 |" in table
    (tmp_path / "table1.json").write_text("{broken")
    with pytest.raises(CwbpError, match=r"table1\.json"):
        benchmark.run_benchmark(trials=1, configs=["full"], resume=True, **kw)


def test_benchmark_trial_processes_survive_crashes_and_errors(monkeypatch):
    from cwbp_planner.threads import THREADS_ENV

    monkeypatch.delenv(THREADS_ENV, raising=False)
    fake = str(Path(__file__).with_name("bench_fake_trial.py").resolve()) + ":run_trial"
    jobs = [("full", s, (0.0, 0.1)) for s in ("hole_step_over", "crash", "raise", "stairs")]
    got = []
    benchmark._run_in_processes(jobs, 2, got.append, trial_fn=fake)
    by_seq = {t.sequence: t for t in got}
    assert sorted(by_seq) == sorted(s for _, s, _ in jobs)  # every trial is recorded once
    assert not by_seq["crash"].feasible and "exit code 6" in by_seq["crash"].reason
    assert not by_seq["raise"].feasible and "ValueError: no such spawn" in by_seq["raise"].reason
    for ok in ("hole_step_over", "stairs"):
        assert by_seq[ok].feasible and by_seq[ok].reason == "threads=1"


def test_margin_plot_draws_the_full_pipelines_feasible_trials(tmp_path, monkeypatch):
    def trial(config: str, feasible: bool) -> benchmark.Trial:
        return benchmark.Trial(
            config=config,
            sequence="hole_step_over",
            base_xy=(0.0, 0.0),
            feasible=feasible,
            reason="" if feasible else "x",
            solve_time=1.0,
            stage_times={},
            t=[0.0, 0.04],
            min_distance=[0.01, 0.02],
            joint_margin=[0.1, 0.2],
        )

    import matplotlib.axes

    drawn = []
    plot = matplotlib.axes.Axes.plot
    monkeypatch.setattr(
        matplotlib.axes.Axes, "plot", lambda self, *a, **k: drawn.append(a) or plot(self, *a, **k)
    )
    out = tmp_path / "fig5.png"
    trials = [trial("full", True), trial("full", False), trial("no-knee", True)]
    benchmark.margin_plot(trials, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(drawn) == 2  # one feasible full trial: its margin and its distance
    drawn.clear()
    benchmark.margin_plot([trials[2]], out)  # no full trial: the ablation's are drawn
    assert len(drawn) == 2


def test_table1_from_a_dataset_keeps_its_verdicts_and_remeasures_its_margins(tmp_path):
    # Two stored full-pipeline plans of cwbp-g1-v5 (one feasible, one 15.6 cm deep) and a
    # job that left no plan: three trials, the margins recomputed from the knots agree
    # with the planner's own check, the failed job is a failed trial with its message.
    import dataclasses
    import json

    from cwbp_gym.dataset.reader import read_meta, read_plans
    from cwbp_gym.dataset.writer import DatasetWriter

    src = Path(__file__).resolve().parents[2] / "datasets" / "cwbp-g1-v5.h5"
    _, plans = read_plans(src, sequence="hole_step_over")
    deep = next(p for p in plans if p.feasibility.max_penetration > 0.1)
    _, ok = read_plans(src, sequence="hole_step_on", feasible=True)
    spec = json.loads(ok[0].job_spec)
    failure = dict(
        job_id="0" * 16,
        job_spec=json.dumps({**spec, "initial_base_xy": [0.01, -0.02]}),
        kind="crash",
        message="worker exited with code -9",
        attempts=3,
    )
    path = tmp_path / "two-v1.h5"
    with DatasetWriter(path, dataclasses.replace(read_meta(src), name="two-v1")) as w:
        w.add(deep)
        w.add(ok[0])
        w.add_failure(json.dumps(failure))
    config, trials = benchmark.trials_from_dataset(path)
    assert config == "full" and len(trials) == 3
    by_xy = {t.base_xy: t for t in trials}
    good = by_xy[tuple(float(v) for v in ok[0].initial_base_xy)]
    bad = by_xy[tuple(float(v) for v in deep.initial_base_xy)]
    crashed = by_xy[(0.01, -0.02)]
    assert good.feasible and not bad.feasible and not crashed.feasible
    assert "crash: worker exited" in crashed.reason and not np.isfinite(crashed.solve_time)
    assert good.solve_time == pytest.approx(sum(ok[0].solve_times.values()))
    assert good.iterations == dict(ok[0].solver_iterations)
    assert -min(bad.min_distance) == pytest.approx(deep.feasibility.max_penetration, abs=1e-6)
    assert min(good.min_distance) > -0.025  # within the accepted penetration
    assert len(good.joint_margin) == len(ok[0].t) and min(good.joint_margin) > -1e-3
    benchmark.write_tables(trials, tmp_path / "t1")
    md = (tmp_path / "t1" / "table1.md").read_text()
    # hole_step_on: the feasible plan and the crashed job; hole_step_over: the deep plan.
    assert "| full (here) | 1/2 (" in md and " | 0/1 |" in md
    assert "| full | 1/3 | 2 |" in md  # the crashed job has no time


def test_a_job_whose_guides_fail_is_recorded_with_the_planners_reason(tmp_path):
    """The build stores no trajectory for a job whose guides failed; its failure record
    carries the planner's reason, not a dataset schema error."""
    import importlib

    from cwbp_gym.errors import PlanInfeasible
    from cwbp_planner.build.driver import build_dataset, build_meta
    from cwbp_planner.build.executors import SerialExecutor
    from cwbp_planner.build.jobs import expand_jobs, registry_targets
    from cwbp_planner.pipeline.job import describe_planner

    plan_module = importlib.import_module("cwbp_planner.pipeline.plan")
    targets = [t for t in registry_targets() if t.sequence == "obstructed_right_step"]
    desc = describe_planner("full")
    (spec,) = expand_jobs(targets, trials=1, planner_config=desc.planner_config)

    def no_guide(*_):
        raise PlanInfeasible("[stage1] IPOPT: Infeasible_Problem_Detected")

    out = tmp_path / "cwbp-test-v1.h5"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plan_module, "build_guide", no_guide)
        report = build_dataset(
            specs=[spec],
            out=out,
            job_fn="cwbp_planner.pipeline.job:run_job",
            executor=SerialExecutor(),
            meta=build_meta(desc, targets, "cwbp-test-v1"),
            progress=False,
        )
    assert (report.ok, report.failed) == (0, 1)
    from cwbp_gym.dataset.reader import read_failures

    (record,) = read_failures(out)
    assert record["job_id"] == spec.job_id and record["kind"] == "error"
    assert "Infeasible_Problem_Detected" in record["message"]
    assert "schema" not in record["message"]


def test_a_testbeds_own_settings_reach_plan_and_build_dataset_alike():
    """`TESTBED_SETTINGS` is one fact: `pipeline_config` for the testbed, the job specs of
    ``build-dataset`` and those `plan` makes for a named configuration agree, so a plan
    made by `plan` has the job id the build gives it."""
    from cwbp_gym.registry import load_sequence, load_testbed
    from cwbp_planner.build.jobs import expand_jobs, registry_targets
    from cwbp_planner.pipeline import TESTBED_SETTINGS, job_spec, pipeline_config
    from cwbp_planner.pipeline.job import describe_planner

    stairs = pipeline_config("full", "TiltedStairs")
    assert stairs.stage3.max_qp_iters == TESTBED_SETTINGS["TiltedStairs"]["stage3.max_qp_iters"]
    assert stairs.stage3.max_qp_iters != pipeline_config("full").stage3.max_qp_iters
    assert pipeline_config("full", "Hole") == pipeline_config("full")
    # Each Table I configuration keeps its own ablation under the testbed's settings.
    assert not pipeline_config("no-dyn-pass", "TiltedStairs").stage3.dynamic_pass
    desc = describe_planner("full")
    targets = [t for t in registry_targets() if t.testbed in ("TiltedStairs", "Hole")]
    configs = {"TiltedStairs": desc.config_for("TiltedStairs")}
    specs = expand_jobs(
        targets, trials=1, planner_config=desc.planner_config, testbed_configs=configs
    )
    for spec in specs:
        seq = load_sequence(spec.sequence)
        tb = load_testbed(spec.testbed)
        mine = job_spec(tb, seq, spec.initial_base_xy, pipeline_config("full", tb.name))
        assert mine.job_id == spec.job_id, spec.sequence
