"""DCOL proximity α* against coal's distance query, per shape pair, on the same poses.

Prints one markdown table: µs per pair for the value and for value + gradient, single
calls (`proximity`, `proximity_and_gradient` on `Pose` objects) and batched
(`proximity_batch` over N poses), next to coal's signed-distance query on the same pairs
(`coal.ComputeDistance` with prebuilt geometries and `Transform3s`, the fastest coal path;
the next column adds building the two `Transform3s` from NumPy, which a caller holding
NumPy poses pays) and the ratio batched value+gradient / coal query. Each time is the best
of ``--repeats`` runs.

    .venv/bin/python benchmarks/bench_dcol.py [--n 1000] [--single 200] [--repeats 5]
        [--pairs sphere-capsule ...]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import coal
import numpy as np

from cwbp_planner.collision import (
    Box,
    Capsule,
    Ellipsoid,
    Polytope,
    Pose,
    Sphere,
    proximity,
    proximity_and_gradient,
    proximity_batch,
)
from cwbp_planner.collision.coal_bridge import to_coal
from cwbp_planner.collision.rotations import random_rotations


def bench_shapes() -> dict[str, object]:
    """The benchmark's shapes, one of each kind (also used by `bench_socp.py`)."""
    pts = np.random.default_rng(7).normal(size=(14, 3)) * np.array([0.09, 0.12, 0.07])
    return {
        "sphere": Sphere(0.06),
        "capsule": Capsule(0.12, 0.45),
        "ellipsoid": Ellipsoid.from_semi_axes([0.06, 0.12, 0.2]),
        "box": Box([0.05, 0.1, 0.15]),
        "polytope": Polytope.from_vertices(pts - pts.mean(axis=0)),
    }


def _best(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _poses(rng: np.random.Generator, n: int, reach: float) -> tuple[np.ndarray, ...]:
    ra, rb = random_rotations(rng, n), random_rotations(rng, n)
    pa = rng.normal(scale=0.05, size=(n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return pa, ra, pa + u * rng.uniform(0.2, 1.5, size=(n, 1)) * reach, rb


def _row(shape_a, shape_b, n: int, n_single: int, repeats: int) -> list[float]:
    rng = np.random.default_rng(0)
    pa, ra, pb, rb = _poses(rng, n, shape_a.size + shape_b.size)
    k = min(n_single, n)
    poses = [(Pose(pa[i], ra[i]), Pose(pb[i], rb[i])) for i in range(k)]

    def single_value() -> None:
        for a, b in poses:
            proximity(shape_a, a, shape_b, b)

    def single_grad() -> None:
        for a, b in poses:
            proximity_and_gradient(shape_a, a, shape_b, b).gradient  # noqa: B018

    def batch_value() -> None:
        proximity_batch(shape_a, shape_b, pa, ra, pb, rb, gradient=False)

    def batch_grad() -> None:
        proximity_batch(shape_a, shape_b, pa, ra, pb, rb).gradient  # noqa: B018

    (ga, la), (gb, lb) = to_coal(shape_a), to_coal(shape_b)
    query = coal.ComputeDistance(ga, gb)
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    res = coal.DistanceResult()
    tfs = [
        (coal.Transform3s(ra[i] @ la, pa[i]), coal.Transform3s(rb[i] @ lb, pb[i])) for i in range(n)
    ]
    rot_a, rot_b = ra @ la, rb @ lb

    def coal_query() -> None:
        for ta, tb in tfs:
            query(ta, tb, req, res)

    def coal_with_transforms() -> None:
        for i in range(n):
            query(coal.Transform3s(rot_a[i], pa[i]), coal.Transform3s(rot_b[i], pb[i]), req, res)

    us = 1e6
    row = [
        _best(single_value, repeats) / k * us,
        _best(single_grad, repeats) / k * us,
        _best(batch_value, repeats) / n * us,
        _best(batch_grad, repeats) / n * us,
        _best(coal_query, repeats) / n * us,
        _best(coal_with_transforms, repeats) / n * us,
    ]
    return [*row, row[3] / row[4]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="pairs per batched call")
    parser.add_argument("--single", type=int, default=200, help="single calls timed per pair type")
    parser.add_argument("--repeats", type=int, default=5, help="timing repeats (best is kept)")
    parser.add_argument(
        "--pairs", nargs="*", default=None, help="rows to run, e.g. sphere-capsule (default: all)"
    )
    args = parser.parse_args()
    shapes = bench_shapes()
    names = list(shapes)
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i:]]
    if args.pairs:
        pairs = [p for p in pairs if "-".join(p) in args.pairs]
    header = [
        "pair",
        "single value",
        "single value+grad",
        f"batched value (N={args.n})",
        f"batched value+grad (N={args.n})",
        "coal query",
        "coal incl. Transform3s",
        "ratio batched value+grad / coal",
    ]
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|")
    for a, b in pairs:
        closed = {a, b} <= {"sphere", "capsule"}
        n_single = args.single if closed else max(args.single // 10, 10)
        cells = _row(shapes[a], shapes[b], args.n, n_single, args.repeats)
        text = [f"{v:.2f}" if v < 10 else f"{v:.0f}" for v in cells[:-1]]
        print(f"| {a}-{b} | " + " | ".join(text) + f" | {cells[-1]:.2f} |")


if __name__ == "__main__":
    main()
