"""Table I of the paper on this machine: success k/n and mean (std) full-pipeline solve time
per contact sequence and pipeline configuration, plus the safety-margin plot of Fig. 5.

``cwbp-planner benchmark --testbed ObstructedHole --sequence obstructed_left_step
--trials 10 --configs full,no-knee,lin-interp,no-stage2,no-dyn-pass --out bench/``
writes ``table1.md`` (the paper's layout), ``table1.json`` (every trial) and
``fig5_margins.png`` (joint-limit margins and minimum signed distances over time across
the feasible trials of each sequence).

Success = the independent feasibility check of `cwbp_planner.stage3.feasibility` passes.
Initial base positions are drawn uniformly (seeded) from the testbed's spawn domain.
"""

from __future__ import annotations

import faulthandler
import json
import multiprocessing
import multiprocessing.connection as mpc
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cwbp_gym.errors import CwbpError
from cwbp_gym.registry import list_sequences, load_sequence, load_testbed
from cwbp_planner.build.jobs import load_callable

#: The paper's Table I (success out of 10, mean (std) solve time [s]); REFERENCE.md.
PAPER_TABLE1: dict[str, dict[str, str]] = {
    "full": {
        "tilted_stairs_opposing_hand_foot": "10/10 (174 (57))",
        "hole_step_over": "10/10 (125 (31))",
        "hole_step_on": "10/10 (180 (41))",
        "obstructed_left_step": "7/10 (191 (37))",
        "obstructed_right_step": "6/10 (332 (235))",
    },
    "no-knee": {"tilted_stairs_opposing_hand_foot": "9/10 (352 (147))"},
    "lin-interp": {"tilted_stairs_opposing_hand_foot": "7/10 (632 (121))"},
    "no-stage2": {
        "tilted_stairs_opposing_hand_foot": "10/10 (255 (79))",
        "hole_step_over": "10/10 (131 (20))",
        "hole_step_on": "10/10 (189 (37))",
        "obstructed_left_step": "1/10 (188)",
        "obstructed_right_step": "0/10",
    },
    "no-dyn-pass": {
        "tilted_stairs_opposing_hand_foot": "10/10 (133 (28))",
        "hole_step_over": "7/10 (140 (44))",
        "hole_step_on": "10/10 (163 (102))",
        "obstructed_left_step": "4/10 (216 (33))",
        "obstructed_right_step": "5/10 (233 (85))",
    },
}


@dataclass
class Trial:
    config: str
    sequence: str
    base_xy: tuple[float, float]
    feasible: bool
    reason: str
    solve_time: float  # [s], all stages
    stage_times: dict[str, float] = field(default_factory=dict)
    #: Iterations per stage and Stage-3 pass (`Plan.solver_iterations`: which passes ran).
    iterations: dict[str, int] = field(default_factory=dict)
    t: list[float] = field(default_factory=list)
    min_distance: list[float] = field(default_factory=list)
    joint_margin: list[float] = field(default_factory=list)


#: The row suffix of trials warm-started from another plan (`trials_from_dataset`).
WARM_SUFFIX = "+warm"


def spawn_positions(testbed, trials: int, seed: int = 0) -> list[tuple[float, float]]:
    """``trials`` base positions (x, y) [m] uniform in the spawn domain (seeded)."""
    rng = np.random.default_rng(seed)
    return [
        (
            round(float(rng.uniform(*testbed.spawn.x)), 4),
            round(float(rng.uniform(*testbed.spawn.y)), 4),
        )
        for _ in range(trials)
    ]


def run_trial(config: str, sequence: str, base_xy) -> Trial:
    from cwbp_planner.pipeline import plan

    seq = load_sequence(sequence)
    t0 = time.perf_counter()
    result = plan(seq.testbed, seq, base_xy, None, config)
    elapsed = time.perf_counter() - t0
    p, rep = result.plan, result.report
    return Trial(
        config=config,
        sequence=sequence,
        base_xy=tuple(base_xy),
        feasible=p.feasibility.feasible,
        reason=p.feasibility.reason,
        solve_time=elapsed,
        stage_times=dict(p.solve_times),
        iterations={k: int(v) for k, v in p.solver_iterations.items()},
        t=p.t.tolist(),
        min_distance=[] if rep is None else rep.min_distance.tolist(),
        joint_margin=[] if rep is None else rep.joint_margin.tolist(),
    )


def plan_margins(plan, ctx) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 5's margins of a stored plan, as the feasibility check measures them: per knot
    (T,), the smallest signed distance [m] over the check's pairs and the smallest
    joint-limit margin [rad]. ``ctx``: the `RobotContext` of the plan's testbed."""
    from cwbp_planner.stage3.collision_residual import pair_distances
    from cwbp_planner.stage3.feasibility import checked_pairs, joint_margins

    pairs = checked_pairs(ctx)
    min_d = np.array([pair_distances(ctx, q, pairs).min() for q in plan.q])
    return min_d, joint_margins(ctx.model, plan.q)


def trials_from_dataset(source) -> tuple[str, list[Trial]]:
    """Table I trials of a `build-dataset` file, with no planning: ``(config, trials)``,
    the pipeline configuration its planner ran (``planner_config["name"]``) and one trial
    per job, in file order: a plan's stored verdict and reason, its stage times summed
    [s], its iterations and its Fig. 5 margins (`plan_margins`); a job that left no plan
    (crash, timeout, error; the file's failure records) is a failed trial with its
    message. A plan warm-started from another (`JobSpec.warm_start`) is a trial of
    ``CONFIG+warm``, its own row: Table I plans every trial from scratch. A plan whose
    testbed definition differs from the registry's raises `CwbpError` (its margins would
    be measured against other obstacles)."""
    from cwbp_gym.dataset.reader import iter_plans, read_failures, read_meta
    from cwbp_gym.registry import definition_hash
    from cwbp_planner.stage3 import RobotContext
    from cwbp_planner.stage3.testbed import environment_obstacles

    meta = read_meta(source)
    config = str(meta.planner_config.get("name", "?"))
    contexts: dict[str, object] = {}
    trials = []
    for plan in iter_plans(source):
        want = plan.spec.get("testbed_hash")
        if want and want != definition_hash("testbed", plan.testbed):
            raise CwbpError(
                f"{source}: plan {plan.job_id} was planned on another definition of testbed "
                f"{plan.testbed!r} than the registry's; its margins cannot be remeasured"
            )
        if plan.testbed not in contexts:
            tb = load_testbed(plan.testbed)
            contexts[plan.testbed] = RobotContext.build(environment_obstacles(tb), tb.joint_limits)
        min_d, margin = plan_margins(plan, contexts[plan.testbed])
        trials.append(
            Trial(
                config=f"{config}{WARM_SUFFIX}" if plan.spec.get("warm_start") else config,
                sequence=plan.sequence,
                base_xy=(float(plan.initial_base_xy[0]), float(plan.initial_base_xy[1])),
                feasible=bool(plan.feasibility.feasible),
                reason=plan.feasibility.reason or "feasible",
                solve_time=float(sum(plan.solve_times.values())),
                stage_times=dict(plan.solve_times),
                iterations=dict(plan.solver_iterations),
                t=np.asarray(plan.t).tolist(),
                min_distance=min_d.tolist(),
                joint_margin=margin.tolist(),
            )
        )
    for rec in read_failures(source):
        spec = json.loads(rec["job_spec"])
        row = f"{config}{WARM_SUFFIX}" if spec.get("warm_start") else config
        trials.append(
            _failed_trial(
                (row, spec["sequence"], spec["initial_base_xy"]),
                f"{rec['kind']}: {rec['message']}",
            )
        )
    return config, trials


def _write_trials(trials: list[Trial], out: Path) -> None:
    tmp = out / "table1.json.tmp"
    tmp.write_text(json.dumps([r.__dict__ for r in trials]))
    tmp.replace(out / "table1.json")  # an interrupted write never truncates the record


def write_tables(trials: list[Trial], out: Path) -> None:
    """``out/table1.json`` (every trial), ``out/table1.md`` (every configuration and
    sequence present, next to the paper's) and ``out/fig5_margins.png``."""
    from cwbp_planner.pipeline import PIPELINE_CONFIGS  # Table I's row order

    out.mkdir(parents=True, exist_ok=True)
    _write_trials(trials, out)
    present = list(dict.fromkeys(t.config for t in trials))
    all_configs = [c for c in PIPELINE_CONFIGS if c in present]
    all_configs += [c for c in present if c not in all_configs]  # warm-started rows last
    all_seqs = [s for s in list_sequences() if any(t.sequence == s for t in trials)]
    table = markdown_table(trials, all_configs, all_seqs)
    (out / "table1.md").write_text(f"{table}\n\n{timing_table(trials, all_configs)}\n")
    margin_plot(trials, out / "fig5_margins.png")


def cell(trials: list[Trial]) -> str:
    """A Table I cell: ``k/n (mean (std))`` over the successful trials' times [s]; "–"
    where nothing was run."""
    if not trials:
        return "–"  # not run
    ok = [t.solve_time for t in trials if t.feasible]
    head = f"{len(ok)}/{len(trials)}"
    if not ok:
        return head
    if len(ok) == 1:
        return f"{head} ({ok[0]:.0f})"
    return f"{head} ({np.mean(ok):.0f} ({np.std(ok, ddof=1):.0f}))"


def markdown_table(trials: list[Trial], configs: list[str], sequences: list[str]) -> str:
    lines = ["| pipeline | " + " | ".join(sequences) + " |", "|---|" + "---|" * len(sequences)]
    papers_shown = set()
    for c in configs:
        row = [cell([t for t in trials if t.config == c and t.sequence == s]) for s in sequences]
        lines.append(f"| {c} (here) | " + " | ".join(row) + " |")
        # The paper planned every trial from scratch: a warm-started row gets the paper's
        # row of its configuration, once per configuration.
        base = c.removesuffix(WARM_SUFFIX)
        if base not in papers_shown:
            papers_shown.add(base)
            ref = PAPER_TABLE1.get(base, {})
            paper = [ref.get(s, "0/10") for s in sequences]
            lines.append(f"| {base} (paper) | " + " | ".join(paper) + " |")
    return "\n".join(lines)


def timing_table(trials: list[Trial], configs: list[str]) -> str:
    """Per configuration, over all its trials (feasible or not, failed jobs left out of
    the times): success, median, 90th percentile and largest solve time [s]: the planner
    speed targets are on these, not on Table I's mean over successes."""
    lines = [
        "| pipeline | success | trials timed | median [s] | p90 [s] | max [s] |",
        "|---|---|---|---|---|---|",
    ]
    for c in configs:
        mine = [t for t in trials if t.config == c]
        times = np.array([t.solve_time for t in mine if np.isfinite(t.solve_time)])
        ok = sum(t.feasible for t in mine)
        if len(times):
            med, p90, top = np.median(times), np.percentile(times, 90), times.max()
            stats = f"{med:.0f} | {p90:.0f} | {top:.0f}"
        else:
            stats = "– | – | –"
        lines.append(f"| {c} | {ok}/{len(mine)} | {len(times)} | {stats} |")
    return "\n".join(lines)


def margin_plot(trials: list[Trial], out: Path) -> None:
    """Fig. 5: smallest joint-limit margin and smallest signed distance over time, each
    feasible trial of each sequence one line; the full pipeline's trials only when the
    run has any (the paper's figure is of the full method)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [t for t in trials if t.feasible and t.t]
    if any(t.config == "full" for t in ok):
        ok = [t for t in ok if t.config == "full"]
    seqs = sorted({t.sequence for t in ok})
    fig, axes = plt.subplots(
        2, max(1, len(seqs)), figsize=(4.5 * max(1, len(seqs)), 6), squeeze=False, sharex="col"
    )
    for j, s in enumerate(seqs):
        for t in (x for x in ok if x.sequence == s):
            axes[0, j].plot(t.t, t.joint_margin, lw=1, alpha=0.8)
            axes[1, j].plot(t.t, 100 * np.asarray(t.min_distance), lw=1, alpha=0.8)
        axes[0, j].set_title(s, fontsize=9)
        axes[1, j].axhline(0.0, color="k", lw=0.8)
        axes[1, j].set_xlabel("time [s]")
    axes[0, 0].set_ylabel("min joint-limit margin [rad]")
    axes[1, 0].set_ylabel("min signed distance [cm]")
    configs = ", ".join(sorted({t.config for t in ok}))
    fig.suptitle(f"Safety margins of feasible plans ({configs}; paper Fig. 5)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _key(config: str, sequence: str, base_xy) -> tuple:
    return (config, sequence, tuple(round(float(v), 4) for v in base_xy))


def load_trials(path: Path) -> list[Trial]:
    """Trials of an earlier run's ``table1.json`` (``[]`` if absent); a file that does not
    parse raises `CwbpError` naming it (it is never overwritten silently)."""
    if not path.exists():
        return []
    try:
        rows = json.loads(path.read_text())
        return [Trial(**{**r, "base_xy": tuple(r["base_xy"])}) for r in rows]
    except (ValueError, TypeError, KeyError) as exc:
        raise CwbpError(f"{path}: not a benchmark trial list ({exc}); move it away") from exc


def _failed_trial(job: tuple, reason: str) -> Trial:
    config, sequence, base_xy = job
    return Trial(config, sequence, tuple(base_xy), False, reason, float("nan"))


def _guarded_trial(fn: Callable[..., Trial], job: tuple) -> Trial:
    """``fn(*job)``, or a failed trial naming the exception it raised (not a lost run)."""
    try:
        return fn(*job)
    except Exception as exc:
        return _failed_trial(job, f"{type(exc).__name__}: {exc}")


def _trial_process(conn, trial_fn: str, job: tuple) -> None:
    faulthandler.enable()  # a native crash prints the Python stack it happened under
    conn.send(_guarded_trial(load_callable(trial_fn), job))


def _run_in_processes(
    jobs: list[tuple],
    workers: int,
    record: Callable[[Trial], None],
    trial_fn: str = "cwbp_planner.pipeline.benchmark:run_trial",
) -> None:
    """Each trial ``trial_fn(config, sequence, base_xy)`` in its own spawned process,
    ``workers`` at a time (each with the solver threads of `cwbp_planner.threads`). A
    process that dies (a crash in native code) or raises becomes a failed trial with the
    reason, and the other trials go on."""
    ctx = multiprocessing.get_context("spawn")
    pending, running = list(jobs), {}
    while pending or running:
        while pending and len(running) < workers:
            job = pending.pop(0)
            parent, child = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_trial_process, args=(child, trial_fn, job), daemon=True)
            proc.start()
            child.close()
            running[parent] = (proc, job)
        for conn in mpc.wait(list(running)):
            proc, job = running.pop(conn)
            try:
                trial = conn.recv()
            except (EOFError, OSError):
                proc.join()
                trial = _failed_trial(job, f"planner process died (exit code {proc.exitcode})")
            conn.close()
            proc.join()
            record(trial)


def run_benchmark(
    *,
    testbeds: list[str] | None,
    sequences: list[str] | None,
    trials: int,
    configs: list[str],
    out: Path,
    seed: int = 0,
    progress: bool = True,
    workers: int = 1,
    resume: bool = False,
) -> list[Trial]:
    """Run every (config, sequence, position) and write the table, JSON and Fig. 5.

    ``workers`` > 1 plans each trial in its own process, that many at a time (a crash
    is a failed trial with its reason); with ``resume``
    the trials already in ``out/table1.json`` are kept and not re-planned, and the table
    covers every configuration and sequence present."""
    names = sequences or list_sequences()
    if testbeds:
        names = [s for s in names if load_sequence(s).testbed in testbeds]
    jobs = []
    for s in names:
        tb = load_testbed(load_sequence(s).testbed)
        jobs += [(c, s, xy) for xy in spawn_positions(tb, trials, seed) for c in configs]
    out.mkdir(parents=True, exist_ok=True)
    results: list[Trial] = load_trials(out / "table1.json") if resume else []
    done = {_key(t.config, t.sequence, t.base_xy) for t in results}
    jobs = [j for j in jobs if _key(*j) not in done]
    bar = tqdm(total=len(jobs), desc="benchmark", disable=not progress)

    def record(trial: Trial) -> None:
        results.append(trial)
        bar.update()
        bar.set_postfix(ok=sum(t.feasible for t in results), done=len(results))
        _write_trials(results, out)

    if workers > 1 and len(jobs) > 1:
        _run_in_processes(jobs, workers, record)
    else:
        for j in jobs:
            record(_guarded_trial(run_trial, j))
    bar.close()
    write_tables(results, out)
    return results
