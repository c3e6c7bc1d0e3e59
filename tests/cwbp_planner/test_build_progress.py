"""The build's progress bar: its counts include the job it has just recorded."""

from __future__ import annotations

from pathlib import Path

from cwbp_planner.build.driver import _record
from cwbp_planner.build.executors import Outcome
from cwbp_planner.build.jobs import JobSpec


class _Bar:
    """Records the calls a tqdm bar gets."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, dict]] = []

    def set_postfix(self, **kw) -> None:
        self.calls.append(("postfix", kw))

    def update(self, n: int) -> None:
        self.calls.append(("update", {"n": n}))

    def write(self, text: str) -> None:
        self.calls.append(("write", {"text": text}))


def test_a_failed_job_is_counted_before_the_bar_moves(tmp_path: Path) -> None:
    spec = JobSpec(
        testbed="Hole",
        sequence="hole_step_on",
        knee_style="upright",
        trial=0,
        initial_base_xy=(0.0, 0.0),
        planner_config="{}",
        testbed_hash="t",
        sequence_hash="s",
    )
    counts = {"ok": 0, "infeasible": 0, "failed": 0, "retries": 0}
    bar = _Bar()
    _record(Outcome(spec, "crash", 3, message="worker died"), tmp_path, None, counts, bar)
    kinds = [k for k, _ in bar.calls]
    assert kinds.index("postfix") < kinds.index("update")
    postfix = dict(bar.calls)["postfix"]
    assert postfix == {
        "feasible": 0,
        "infeasible": 0,
        "failed": 1,
        "retries": 0,
        "refresh": False,
    }
