"""The main job (``make run``): the whole story on one confined-space sequence.

1. render the testbed with the sequence's contact targets;
2. plan ``obstructed_left_step`` (seeded spawn) with ``cwbp-planner build-dataset``
   (Stages 1-3) into a one-plan dataset, and draw its kinematic guide;
3. make ``G1ConfinedTrack-ObstructedHole-v0`` on that dataset, replay the plan with zero
   residual (video + tracking-error plot) and evaluate the zero-residual policy;
4. print where everything went.

``python -m cwbp_main --out out/main``
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

# The paper's Fig. 5 scenario: the obstructed hole, left step (its plan from the sample-seed
# 0 spawn passes the feasibility check; the env only serves feasible plans).
TESTBED, SEQUENCE, ENV_ID = (
    "ObstructedHole",
    "obstructed_left_step",
    "G1ConfinedTrack-ObstructedHole-v0",
)


def _step(text: str) -> float:
    print(f"== {text}", flush=True)
    return time.perf_counter()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/main"), help="output folder")
    parser.add_argument("--episodes", type=int, default=3, help="evaluation episodes")
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    import cwbp_gym  # noqa: F401  (sets MUJOCO_GL before MuJoCo loads)
    from cwbp_gym.dataset import load_dataset
    from cwbp_gym.errors import CwbpError
    from cwbp_gym.registry import load_testbed
    from cwbp_gym.scenes import render_testbed
    from cwbp_planner.build.jobs import registry_targets
    from cwbp_planner.cli import main as planner_cli
    from cwbp_planner.guides.plot import plot_guide
    from cwbp_planner.guides.types import KinematicGuide

    t0 = _step(f"render {TESTBED} with the {SEQUENCE} contact targets")
    try:
        render_testbed(TESTBED, out / "testbed.png", sequence=SEQUENCE)
    except CwbpError as exc:
        print(f"   render skipped: {exc}")

    _step(f"plan {SEQUENCE} (Stages 1-3) with cwbp-planner build-dataset")
    target = next(t for t in registry_targets() if t.sequence == SEQUENCE)
    targets = out / "targets.json"
    targets.write_text(json.dumps([{**target.__dict__}]))
    dataset = out / "cwbp-main-v1.h5"
    planner_cli(
        [
            "build-dataset",
            "--targets",
            str(targets),
            "--trials",
            "1",
            "--workers",
            "1",
            "--out",
            str(dataset),
            "--overwrite",
            "--sample-seed",
            "0",
        ]
    )
    plans = load_dataset(dataset, feasible=None).plans
    if not plans:
        print(f"   no plan was produced; see {dataset}.failures / the log above")
        return 1
    plan = plans[0]
    verdict = "feasible" if plan.feasibility.feasible else f"INFEASIBLE ({plan.feasibility.reason})"
    print(
        f"   plan {plan.job_id}: {verdict}; stage times "
        + ", ".join(f"{k} {v:.1f} s" for k, v in plan.solve_times.items())
    )
    if plan.frame_refs:
        ref = next(iter(plan.frame_refs.values()))
        guide = KinematicGuide(
            control_points={f: r.control_points for f, r in plan.frame_refs.items()},
            segment_times=ref.segment_times,
            regions={},
            phase_of_segment=None,
        )
        plot_guide(load_testbed(TESTBED), guide, out / "guide.png", title=f"{SEQUENCE} guide")

    _step(f"replay the plan in {ENV_ID} with zero residual")
    from cwbp_gym.evaluate import evaluate
    from cwbp_gym.replay import replay

    data = load_dataset(dataset, feasible=None)
    video, plot = replay(
        ENV_ID, plan=0, dataset=data, out=out / "replay.mp4", plot=out / "tracking.png"
    )
    _step(f"evaluate the zero-residual policy ({args.episodes} episodes, no randomisation)")
    report = evaluate(
        ENV_ID,
        "zero",
        episodes=args.episodes,
        dr=False,
        dataset=data,
        out_dir=out / "evaluation",
        videos=1,
    )
    print(
        f"   traversal rate {report['traversal_rate']:.2f} ({report['successes']}/"
        f"{args.episodes}), falls {report['falls']}, mean episode "
        f"{report['mean_episode_time']:.2f} s; report {report['report_path']}"
    )
    print(f"== done in {time.perf_counter() - t0:.0f} s; everything is in {out.resolve()}:")
    for p in sorted(out.rglob("*")):
        if p.is_file():
            print(f"   {p}")
    del video, plot
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
