"""The main job (``make run``): the whole story on one confined-space sequence.

1. render the testbed with the sequence's contact targets;
2. plan ``obstructed_left_step`` (seeded spawn) with ``cwbp-planner build-dataset``
   into a one-plan dataset: Stages 1-2, then Stage 3 from the closest plans of the shipped
   dataset at other spawns, retargeted (``--warm-start``; ``--from-scratch``: both
   passes, as Table I), and draw its kinematic guide;
3. show the plan itself: ``plan.mp4``, the planned motion played kinematically (no
   physics) with its contacts and forces, and ``plan.png``, a poster of its phases;
4. make ``G1ConfinedTrack-ObstructedHole-v0`` on that dataset, replay the plan with zero
   residual under PD, in physics (video + tracking-error plot: the baseline the residual
   policy improves on) and evaluate the zero-residual policy;
5. print what each file it wrote is.

``python -m cwbp_main --out out/main``
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cwbp_gym.dataset import Dataset, Plan

# The paper's Fig. 5 scenario: the obstructed hole, left step (its plan from the sample-seed
# 0 spawn passes the feasibility check; the env only serves feasible plans).
TESTBED, SEQUENCE, ENV_ID = (
    "ObstructedHole",
    "obstructed_left_step",
    "G1ConfinedTrack-ObstructedHole-v0",
)
#: What the physics replay is, in its video caption and the summary.
REPLAY_LABEL = "zero-residual PD replay, physics: the baseline the residual policy improves on"

#: File written -> what it is; each step adds its own, the summary prints them.
Artefacts = dict[Path, str]


def _step(text: str) -> float:
    print(f"== {text}", flush=True)
    return time.perf_counter()


def render_testbed_step(out: Path, artefacts: Artefacts) -> None:
    """The testbed picture with the sequence's contact targets (skipped without OpenGL)."""
    from cwbp_gym.errors import CwbpError
    from cwbp_gym.scenes import render_testbed

    _step(f"render {TESTBED} with the {SEQUENCE} contact targets")
    try:
        path = render_testbed(TESTBED, out / "testbed.png", sequence=SEQUENCE)
    except CwbpError as exc:
        print(f"   render skipped: {exc}")
        return
    artefacts[path] = f"the {TESTBED} testbed with the {SEQUENCE} contact targets"


def plan_step(out: Path, artefacts: Artefacts, warm_start: str | None) -> Dataset | None:
    """Plan the sequence with ``cwbp-planner build-dataset`` into a one-plan dataset, its
    Stage 3 from the closest plans of dataset ``warm_start`` at other spawns (None: from
    scratch); the dataset with every plan (feasible or not), None when no plan was
    produced."""
    from cwbp_gym.dataset import load_dataset
    from cwbp_planner.build.jobs import registry_targets
    from cwbp_planner.cli import main as planner_cli

    how = f"Stage 3 warm-started from {warm_start}" if warm_start else "Stages 1-3"
    _step(f"plan {SEQUENCE} ({how}) with cwbp-planner build-dataset")
    target = next(t for t in registry_targets() if t.sequence == SEQUENCE)
    targets, dataset = out / "targets.json", out / "cwbp-main-v1.h5"
    targets.write_text(json.dumps([{**target.__dict__}]))
    artefacts[targets] = "the build-dataset target (testbed, sequence, spawn domain)"
    warm = ["--warm-start", warm_start] if warm_start else []
    planner_cli(
        ["build-dataset", "--targets", str(targets), "--trials", "1", "--workers", "1",
         "--out", str(dataset), "--overwrite", "--sample-seed", "0", *warm]
    )  # fmt: skip
    data = load_dataset(dataset, feasible=None) if dataset.is_file() else None
    if data is None or not data.plans:
        print(f"   no plan was produced; see {dataset}.failures / the log above")
        return None
    artefacts[dataset] = "the one-plan dataset (Stages 1-3 and the feasibility check)"
    plan = data.plans[0]
    verdict = "feasible" if plan.feasibility.feasible else f"INFEASIBLE ({plan.feasibility.reason})"
    print(
        f"   plan {plan.job_id}: {verdict}; stage times "
        + ", ".join(f"{k} {v:.1f} s" for k, v in plan.solve_times.items())
    )
    return data


def guide_step(out: Path, plan: Plan, artefacts: Artefacts) -> None:
    """Plot the plan's Stage 1-2 kinematic guide (its frames' Bezier paths)."""
    from cwbp_gym.registry import load_testbed
    from cwbp_planner.guides.plot import plot_guide
    from cwbp_planner.guides.types import KinematicGuide

    if not plan.frame_refs:
        return
    ref = next(iter(plan.frame_refs.values()))
    guide = KinematicGuide(
        control_points={f: r.control_points for f, r in plan.frame_refs.items()},
        segment_times=ref.segment_times,
        regions={},
        phase_of_segment=None,
    )
    path = out / "guide.png"
    plot_guide(load_testbed(TESTBED), guide, path, title=f"{SEQUENCE} guide")
    artefacts[path] = "the plan's Stage 1-2 kinematic guide (frame paths)"


def plan_video_step(out: Path, data: Dataset, artefacts: Artefacts) -> None:
    """The planned motion itself: ``plan.mp4`` (kinematic, tracking and side views) and
    its poster ``plan.png`` (skipped without OpenGL)."""
    from cwbp_gym.errors import CwbpError
    from cwbp_gym.plan_video import render_plan

    t0 = _step("render the planned motion (kinematic: the plan's states, no physics)")
    try:
        r = render_plan(data, 0, out=out / "plan.mp4", poster=out / "plan.png", side=True)
    except CwbpError as exc:
        print(f"   render skipped: {exc}")
        return
    print(f"   {r.frames} frames at {r.fps:g} fps in {time.perf_counter() - t0:.0f} s")
    artefacts[r.video] = (
        "the planned motion, kinematic (the plan's states, no physics): contacts, planned "
        "forces, phases; tracking and side views"
    )
    artefacts[r.poster] = "poster of the planned motion, one panel per contact phase"


def replay_step(out: Path, data: Dataset, artefacts: Artefacts) -> None:
    """Replay the plan in the env with zero residual under PD: the physics baseline."""
    from cwbp_gym.replay import replay

    _step(f"replay the plan in {ENV_ID}: {REPLAY_LABEL}")
    video, plot = replay(
        ENV_ID, plan=0, dataset=data, out=out / "replay.mp4", plot=out / "tracking.png",
        label=REPLAY_LABEL,
    )  # fmt: skip
    artefacts[video] = REPLAY_LABEL
    artefacts[plot] = "tracking errors of that replay over time"


def evaluate_step(out: Path, data: Dataset, episodes: int, artefacts: Artefacts) -> None:
    """Evaluate the zero-residual policy (no randomisation), one episode recorded."""
    from cwbp_gym.evaluate import evaluate

    _step(f"evaluate the zero-residual policy ({episodes} episodes, no randomisation)")
    report = evaluate(
        ENV_ID, "zero", episodes=episodes, dr=False, dataset=data,
        out_dir=out / "evaluation", videos=1,
    )  # fmt: skip
    print(
        f"   traversal rate {report['traversal_rate']:.2f} ({report['successes']}/"
        f"{episodes}), falls {report['falls']}, mean episode "
        f"{report['mean_episode_time']:.2f} s; report {report['report_path']}"
    )
    artefacts[Path(report["report_path"])] = "zero-residual evaluation: traversal, errors, falls"
    for v in report["videos"]:
        artefacts[Path(v)] = "zero-residual evaluation episode, physics"


def summary(out: Path, artefacts: Artefacts, seconds: float) -> None:
    """One line per file written: what it is (files of no step listed by name)."""
    root = out.resolve()
    print(f"== done in {seconds:.0f} s; everything is in {root}:")
    known = {p.resolve() for p in artefacts}
    for path, what in artefacts.items():
        print(f"   {path.resolve().relative_to(root)}: {what}")
    for p in sorted(root.rglob("*")):
        if p.is_file() and p not in known:
            print(f"   {p.relative_to(root)}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/main"), help="output folder")
    parser.add_argument("--episodes", type=int, default=3, help="evaluation episodes")
    parser.add_argument(
        "--from-scratch",
        action="store_true",
        help="plan Stage 3 with both passes (Table I's protocol) instead of from the "
        "closest plan of the default dataset at another spawn",
    )
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    import cwbp_gym  # noqa: F401  (sets MUJOCO_GL before MuJoCo loads)

    t0, artefacts = time.perf_counter(), {}
    render_testbed_step(out, artefacts)
    from cwbp_gym.envs.registration import DEFAULT_DATASET

    data = plan_step(out, artefacts, None if args.from_scratch else DEFAULT_DATASET)
    if data is None:
        return 1
    guide_step(out, data.plans[0], artefacts)
    plan_video_step(out, data, artefacts)
    feasible = data.plans[0].feasibility.feasible
    if feasible:
        replay_step(out, data, artefacts)
        evaluate_step(out, data, args.episodes, artefacts)
    else:
        print("== replay and evaluation skipped: the env serves feasible plans only")
    summary(out, artefacts, time.perf_counter() - t0)
    return 0 if feasible else 1


if __name__ == "__main__":
    raise SystemExit(main())
