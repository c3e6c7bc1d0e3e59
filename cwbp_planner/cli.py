"""``cwbp-planner``: build, check, describe, merge and export reference-plan datasets; plan guides;
run the Table I benchmark.

Subcommands are declared with `cwbp_gym.clikit` (a run function, and a function adding its
arguments) and only parse arguments and call the planner; heavy imports happen inside the
run functions.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from cwbp_gym.clikit import CommandLine
from cwbp_gym.errors import CwbpError

__all__ = ["CLI", "build_parser", "main"]

CLI = CommandLine(
    "cwbp-planner", "Whole-body plans for the G1 in confined spaces.", catch_interrupt=True
)


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _build_dataset_arguments(p: argparse.ArgumentParser) -> None:
    from cwbp_planner.build.jobs import DEFAULT_JOB_FN  # the --job-fn default, for --help

    p.add_argument(
        "--testbeds",
        type=_csv,
        default=None,
        metavar="A,B",
        help="comma-separated testbeds (default: every testbed of the targets)",
    )
    p.add_argument(
        "--trials",
        type=int,
        default=10,
        metavar="N",
        help="initial base positions per sequence (default 10, the paper's protocol)",
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="FILE",
        help="dataset to write, e.g. datasets/cwbp-g1-v1.h5",
    )
    p.add_argument(
        "--name",
        default=None,
        help="dataset id name-vN (default: the file's stem, or STEM-v1 when the stem is not "
        "an id: narrow.h5 -> narrow-v1, with a note)",
    )
    _executor_arguments(p)
    p.add_argument(
        "--job-fn",
        default=DEFAULT_JOB_FN,
        metavar="MODULE:FUNC",
        help=f"job function run_job(spec) -> Plan (default {DEFAULT_JOB_FN}); "
        "its module must also define describe_planner()",
    )
    p.add_argument(
        "--targets",
        type=Path,
        default=None,
        metavar="FILE.json",
        help="explicit targets instead of the testbed registry: a JSON list of "
        "{testbed, sequence, knee_styles, spawn_domain, testbed_hash, sequence_hash}",
    )
    p.add_argument(
        "--knee-mode",
        choices=("product", "random"),
        default="product",
        help="product: every knee style at every position; random: one per position",
    )
    p.add_argument(
        "--sample-seed",
        type=int,
        default=0,
        help="seed of the initial-position sampling (default 0)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one planner setting for every job, recorded in each job spec and "
        "the dataset (repeatable), e.g. --set stage3.max_qp_iters=300",
    )
    p.add_argument(
        "--warm-start",
        default=None,
        metavar="DATASET",
        help="start each job's Stage 3 from the closest feasible plans of its sequence in "
        "DATASET at other spawns (--warm-candidates), retargeted to its own, in place of the "
        "two passes (the job spec records them); DATASET is a registry name or a path every "
        "worker can read",
    )
    p.add_argument(
        "--warm-candidates",
        type=int,
        default=None,
        metavar="N",
        help="with --warm-start: the N closest plans (default "
        "cwbp_planner.build.jobs.WARM_CANDIDATES, 2), tried closest first until one ends "
        "feasible",
    )
    p.add_argument(
        "--warm-only",
        action="store_true",
        help="with --warm-start: store what the warm start ends with, without planning a "
        "job it leaves infeasible from scratch as well (the warm start alone, in its time)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _executor_arguments(p: argparse.ArgumentParser) -> None:
    """build-dataset's options of how jobs run: workers, executor, resume, timeouts."""
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="worker processes for --executor process (default: all CPUs)",
    )
    p.add_argument(
        "--executor",
        choices=("process", "ray", "serial"),
        default="process",
        help="process: local spawn pool (default); ray: a Ray cluster; "
        "serial: in this process, for debugging",
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (e.g. auto or ray://host:10001); default: local",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted build or add missing plans to FILE",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="discard an existing FILE and unfinished journal"
    )
    p.add_argument(
        "--job-timeout",
        type=float,
        default=1800.0,
        metavar="S",
        help="seconds per attempt before a worker is killed as hung (default 1800, "
        "about 5x the paper's slowest mean pipeline time of 332 s)",
    )
    p.add_argument(
        "--max-retries",
        type=int,
        default=2,
        metavar="K",
        help="resubmissions of a job whose worker crashed or hung (default 2)",
    )


@CLI.command(
    "build-dataset",
    help="plan testbed x sequence x knee style x initial positions",
    description="Expand targets into job specs, run the planner on them in parallel and "
    "write an HDF5 dataset. Finished plans survive crashes; --resume skips them.",
    arguments=_build_dataset_arguments,
)
def _build_dataset(a: argparse.Namespace) -> int:
    from cwbp_planner.build.driver import build_dataset, build_meta, dataset_name_for
    from cwbp_planner.build.executors import make_executor
    from cwbp_planner.build.jobs import (
        assign_warm_starts,
        describe_job_module,
        expand_jobs,
        job_configs,
        resolve_targets,
    )

    if a.workers < 1 or a.max_retries < 0 or a.trials < 1:
        raise CwbpError("--workers and --trials must be >= 1 and --max-retries >= 0")
    targets = resolve_targets(a.testbeds, a.targets)
    desc = describe_job_module(a.job_fn)
    # A testbed's own settings first, then --set over every job's configuration.
    default, configs = job_configs(desc, targets, a.set)
    if a.set:
        desc = dataclasses.replace(desc, planner_config=default)
    specs = expand_jobs(
        targets,
        trials=a.trials,
        planner_config=desc.planner_config,
        sample_seed=a.sample_seed,
        knee_mode=a.knee_mode,
        testbed_configs=configs,
    )
    if (a.warm_only or a.warm_candidates is not None) and not a.warm_start:
        raise CwbpError("--warm-only and --warm-candidates need --warm-start DATASET")
    if a.warm_start:
        more = {} if a.warm_candidates is None else {"candidates": a.warm_candidates}
        specs = assign_warm_starts(specs, a.warm_start, warm_only=a.warm_only, **more)
    name, note = (a.name, None) if a.name else dataset_name_for(a.out)
    if note:
        print(f"note: {note}")
    meta = build_meta(desc, targets, name)
    executor = make_executor(
        a.executor,
        workers=a.workers,
        job_timeout=a.job_timeout,
        max_retries=a.max_retries,
        address=a.address,
    )
    r = build_dataset(
        specs=specs,
        out=a.out,
        job_fn=a.job_fn,
        executor=executor,
        meta=meta,
        resume=a.resume,
        overwrite=a.overwrite,
        progress=not a.no_progress,
    )
    print(
        f"{r.out}: {r.n_plans} plans; this run {r.ok} planned ({r.infeasible} infeasible), "
        f"{r.failed} failed, {r.retries} retries, {r.skipped}/{r.total} already done"
    )
    if r.interrupted:
        print("interrupted: finished plans are kept; run again with --resume to finish")
        return 130
    return 0


def _validate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, help="dataset file to check")
    p.add_argument(
        "--dynamics-hook",
        default=None,
        metavar="MODULE:FUNC",
        help="hook(plan, meta) -> max dynamics defect, using the robot model "
        "(default cwbp_planner.pipeline:dynamics_defect; skipped if absent)",
    )


@CLI.command(
    "validate",
    help="check a dataset file thoroughly",
    description="Schema, checksums, and feasibility metrics recomputed from "
    "the stored arrays. Exit status 1 if any problem is found.",
    arguments=_validate_arguments,
)
def _validate(a: argparse.Namespace) -> int:
    from cwbp_planner.build.tools import validate

    r = validate(a.file, dynamics_hook=a.dynamics_hook)
    for note in r.notes:
        print(f"note: {note}")
    for problem in r.problems:
        print(f"problem: {problem}")
    print(
        f"{a.file}: {'OK' if r.ok else 'INVALID'} ({r.n_plans} plans checked, "
        f"{len(r.problems)} problems)"
    )
    return 0 if r.ok else 1


def _info_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, help="dataset file to summarise")


@CLI.command(
    "info",
    help="summarise a dataset per testbed and sequence",
    description="Provenance and a table of plans, feasibility, failed jobs "
    "and mean (std) solve time per testbed/sequence.",
    arguments=_info_arguments,
)
def _info(a: argparse.Namespace) -> int:
    from cwbp_planner.build.tools import info_table

    print(info_table(a.file))
    return 0


def _merge_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "inputs",
        type=Path,
        nargs="+",
        metavar="FILE",
        help="datasets to combine, in order of precedence",
    )
    p.add_argument("-o", "--out", type=Path, required=True, metavar="FILE", help="dataset to write")
    p.add_argument("--name", default=None, help="dataset id of the result (default: the first's)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")


@CLI.command(
    "merge",
    help="combine datasets (e.g. from different teams)",
    description="Union of the inputs; plans with the same job-spec hash are "
    "kept once (first input wins). Inputs of different robot models are "
    "refused.",
    arguments=_merge_arguments,
)
def _merge(a: argparse.Namespace) -> int:
    from cwbp_gym.dataset import merge_datasets, sidecar_path, verify_checksum

    if len(a.inputs) < 2:
        raise CwbpError("merge needs at least two input files")
    for path in a.inputs:  # a team's file arrives with its sidecar: check it first
        if sidecar_path(path).exists():
            verify_checksum(path)
    r = merge_datasets(a.inputs, a.out, name=a.name, verify=False, overwrite=a.overwrite)
    print(
        f"{r.path}: {r.n_plans} plans ({r.n_duplicates} duplicates dropped, "
        f"{r.n_failures} failed jobs recorded)"
    )
    return 0


def _export_arguments(p: argparse.ArgumentParser) -> None:
    from cwbp_planner.export import FORMATS

    p.add_argument("dataset", help="dataset to export: a registry name (cwbp-g1-v4) or a path")
    p.add_argument(
        "--format",
        choices=tuple(FORMATS),
        required=True,
        help="minari: one Minari dataset, an episode per plan (needs the `minari` extra); "
        "mjlab: one mjlab motion npz per plan, resampled at the envs' 50 Hz policy rate",
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="PATH",
        help="folder to create (must not exist); for minari named NAME-vN, the dataset id "
        "being cwbp/NAME-vN, e.g. $MINARI_DATASETS_PATH/cwbp/g1-v2",
    )
    p.add_argument("--feasible-only", action="store_true", help="leave out infeasible plans")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


@CLI.command(
    "export",
    help="export plans to Minari or mjlab motion files",
    description="Write the plans of a dataset in a format other tools load; the field "
    "contract is docs/export.md. The output is complete or absent.",
    arguments=_export_arguments,
)
def _export(a: argparse.Namespace) -> int:
    from cwbp_planner.export import export_dataset

    r = export_dataset(
        a.dataset, a.format, a.out, feasible_only=a.feasible_only, progress=not a.no_progress
    )
    skipped = f" ({r.n_skipped} infeasible left out)" if r.n_skipped else ""
    print(f"{r.out}: {r.n_plans} plans as {r.format}{skipped}")
    return 0


def _guide_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--testbed", required=True, help="testbed name, e.g. ObstructedHole")
    p.add_argument(
        "--sequence",
        required=True,
        help="contact sequence of the testbed, e.g. obstructed_left_step (a unique "
        "suffix such as left-step is accepted)",
    )
    p.add_argument(
        "--knee-style",
        default=None,
        metavar="S",
        help="knee style of the sequence (default: the sequence's default)",
    )
    p.add_argument(
        "--base-xy",
        default=None,
        metavar="X,Y",
        help="initial base position [m] (default: the testbed's nominal start)",
    )
    p.add_argument(
        "--no-stage2",
        action="store_true",
        help='Stage 1 only (the paper\'s "w/o Stage 2" ablation)',
    )
    p.add_argument(
        "--no-knees",
        action="store_true",
        help='no knee frames (the "spline avoid env w/o knee" baseline)',
    )
    p.add_argument("--out", type=Path, default=None, metavar="FILE.npz", help="guide to write")
    p.add_argument(
        "--plot",
        type=Path,
        default=None,
        metavar="FILE.png",
        help="picture of the frame paths and control points in the testbed",
    )


@CLI.command(
    "guide",
    help="plan a kinematic guide (Stages 1-2) and draw it",
    description="Stage 1 (frame paths in the free regions, reachable) and "
    "Stage 2 (self-collision refinement) for one sequence from one base "
    "position; writes the guide as .npz and a picture of the frame paths.",
    arguments=_guide_arguments,
)
def _guide(a: argparse.Namespace) -> int:
    from cwbp_gym.registry import list_sequences, load_sequence, load_testbed
    from cwbp_planner.guides import GuideConfig, check_guide, plan_guide
    from cwbp_planner.guides.plot import plot_guide

    tb = load_testbed(a.testbed)
    names = list_sequences(a.testbed)
    want = a.sequence.replace("-", "_")
    match = [n for n in names if n == want] or [n for n in names if n.endswith(want)]
    if len(match) != 1:
        raise CwbpError(f"sequence {a.sequence!r} of {a.testbed}: valid: {names}")
    seq = load_sequence(match[0], knee_style=a.knee_style)
    xy = tuple(float(v) for v in _csv(a.base_xy)) if a.base_xy else tb.start.base_xy
    if len(xy) != 2:
        raise CwbpError(f"--base-xy needs X,Y, got {a.base_xy!r}")
    cfg = GuideConfig(stage2=not a.no_stage2, use_knees=not a.no_knees)
    guide = plan_guide(tb, seq, xy, cfg)
    for stage, st in guide.stats.items():
        print(f"{stage}: {st.status}, {st.iterations} iterations, {st.time:.2f} s")
    r = check_guide(tb, seq, xy, guide)
    print(
        f"max violation: region {r.region:.1e} m, reach {r.reach:.1e} m, contact "
        f"{r.contact:.1e} m; min alpha: control points {r.alpha_control_points:.4f}, "
        f"dense {r.alpha_dense:.4f}"
    )
    if a.out:
        guide.to_npz(a.out)
        print(f"wrote {a.out}")
    if a.plot:
        plot_guide(tb, guide, a.plot, title=f"{tb.name} / {seq.name} ({seq.knee_style}) from {xy}")
        print(f"wrote {a.plot}")
    return 0


def _benchmark_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--testbed", type=_csv, default=None, metavar="A,B", help="testbeds (default: all)"
    )
    p.add_argument(
        "--sequence",
        type=_csv,
        default=None,
        metavar="S,T",
        help="sequences (default: every sequence of the testbeds)",
    )
    p.add_argument("--trials", type=int, default=10, help="spawn positions per sequence (10)")
    p.add_argument(
        "--configs",
        type=_csv,
        default=["full"],
        metavar="C,D",
        help="pipeline configurations: full, no-knee, lin-interp, no-stage2, "
        "no-dyn-pass (default: full)",
    )
    p.add_argument("--seed", type=int, default=0, help="spawn sampling seed (default 0)")
    p.add_argument("--out", type=Path, default=Path("out/benchmark"), help="output folder")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="plan in this many processes (default 1; solve times are then "
        "measured under that load)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the trials already in OUT/table1.json and plan only the rest",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--from-dataset",
        type=Path,
        default=None,
        metavar="FILE",
        help="plan nothing: the table of a build-dataset FILE's plans (its planner's "
        "configuration, every job a trial, failed jobs included)",
    )


@CLI.command(
    "benchmark",
    help="the paper's Table I on this machine (success and solve time)",
    description="Plan every sequence of the chosen testbeds from --trials seeded spawn "
    "positions with each pipeline configuration; write table1.md (paper layout, next to "
    "the paper's numbers), table1.json (every trial) and fig5_margins.png.",
    arguments=_benchmark_arguments,
)
def _benchmark(a: argparse.Namespace) -> int:
    from cwbp_planner.pipeline import pipeline_config
    from cwbp_planner.pipeline.benchmark import run_benchmark, trials_from_dataset, write_tables

    if a.from_dataset is not None:
        _, trials = trials_from_dataset(a.from_dataset)
        write_tables(trials, a.out)
        print((a.out / "table1.md").read_text(), end="")
        print(f"wrote {a.out}/table1.md, table1.json, fig5_margins.png ({len(trials)} trials)")
        return 0
    for c in a.configs:
        pipeline_config(c)  # fail early on an unknown name
    if a.workers < 1:
        raise CwbpError(f"--workers must be >= 1, got {a.workers}")
    run_benchmark(
        testbeds=a.testbed,
        sequences=a.sequence,
        trials=a.trials,
        configs=a.configs,
        out=a.out,
        seed=a.seed,
        progress=not a.no_progress,
        workers=a.workers,
        resume=a.resume,
    )
    print((a.out / "table1.md").read_text(), end="")
    print(f"wrote {a.out}/table1.md, table1.json, fig5_margins.png")
    return 0


def _native_solvers_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--build",
        action="store_true",
        help="rebuild libmim-solvers from its PyPI sdist for this CPU (network, cmake and a "
        "C++ compiler; about 2 min on 2 cores)",
    )
    g.add_argument(
        "--wheel", action="store_true", help="reinstall the PyPI wheel of libmim-solvers"
    )
    p.add_argument("--jobs", type=int, default=None, help="compiler processes (default: every CPU)")


@CLI.command(
    "native-solvers",
    help="which solver library this install runs; rebuild it for this CPU",
    description="Print which libmim-solvers this environment loads (the PyPI wheel, built "
    "for baseline x86-64, or a native build). --build compiles it from its sdist with "
    "-march=native (an SQP iteration in 0.5-0.67x the wheel's time here), checks it against "
    "crocoddyl's FDDP and keeps the wheel on any failure; --wheel goes back to the wheel. A "
    "native build rounds differently: its plans are its CPU's, not the wheel's.",
    arguments=_native_solvers_arguments,
)
def _native_solvers(a: argparse.Namespace) -> int:
    from cwbp_planner import native

    if a.build:
        print(f"building {native.PACKAGE} for this CPU ({native.CXXFLAGS}) ...", flush=True)
        native.build_native(jobs=a.jobs)
    elif a.wheel:
        native.restore_wheel()
    print(native.describe_solver_build())
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``cwbp-planner`` argument parser."""
    return CLI.build_parser()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``cwbp-planner``; returns the exit code (2 on a `CwbpError`, 130 when
    interrupted)."""
    return CLI.main(argv)


if __name__ == "__main__":
    sys.exit(main())
