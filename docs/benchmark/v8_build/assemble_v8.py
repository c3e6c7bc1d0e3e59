"""How datasets/cwbp-g1-v8.h5 was put together (run from the repository root).

Hole and ObstructedHole, trials 0-9 of each sequence: the `build-dataset` file of
`out/v8/` (`--testbeds Hole,ObstructedHole --trials 10 --resume` on a copy of the v7
build's file, so trials 0-5 are v7's plans and 6-9 were planned at a91de1e; the planner
commits between leave those testbeds' plans unchanged: their joint limits are the URDF's).
That file also holds the v7 build's two stairs plans made with the URDF's ±15° ankle roll,
which are left out. TiltedStairs: the `build-dataset --testbeds TiltedStairs --resume`
file of `out/v8s/` (seeded with cwbp-g1-v7's four stairs plans, trials 0-3, whose job ids
a default build gives today: the stairs' own settings, `TESTBED_SETTINGS`). Every plan's
job spec records the configuration it was planned with.

    .venv/bin/python docs/benchmark/v8_build/assemble_v8.py OUT.h5 HOLES.h5 STAIRS.h5
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from cwbp_gym.dataset import DatasetWriter, iter_plans, read_failures, read_meta


def main() -> None:
    out, holes, stairs = (Path(a) for a in sys.argv[1:])
    plans = [p for p in iter_plans(holes) if p.testbed != "TiltedStairs"]
    plans += [p for p in iter_plans(stairs) if p.testbed == "TiltedStairs"]
    hole_meta, stairs_meta = read_meta(holes), read_meta(stairs)
    meta = dataclasses.replace(
        hole_meta,
        name="cwbp-g1-v8",
        created="",
        testbed_hashes={**hole_meta.testbed_hashes, **stairs_meta.testbed_hashes},
        sequence_hashes={**hole_meta.sequence_hashes, **stairs_meta.sequence_hashes},
        extra={
            "assembled_by": "docs/benchmark/v8_build/assemble_v8.py",
            **{k: v for k, v in stairs_meta.extra.items() if k == "testbed_settings"},
        },
    )
    # The two sources hold disjoint testbeds here, so no plan comes twice.
    failures = [
        r for r in read_failures(holes) if json.loads(r["job_spec"])["testbed"] != "TiltedStairs"
    ]
    failures += read_failures(stairs)
    with DatasetWriter(out, meta) as w:
        for p in plans:
            w.add(p)
        for rec in failures:
            w.add_failure(json.dumps(rec, sort_keys=True))
    print(f"{out}: {len(plans)} plans")


if __name__ == "__main__":
    main()
