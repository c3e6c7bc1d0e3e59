"""The proximity SOCPs (paper eq. 6): the batched NumPy interior-point method against Clarabel.

For each shape pair it builds the normalised problems exactly as
`cwbp_planner.collision.conic.socp_proximity` does (``p_a = 0``, ``‖p_b‖ = size_a + size_b``,
so ``α̂ = O(1)``) and prints one markdown table: µs per problem for

* ``numpy``: `solve_socp` + `newton_refine` on the whole batch of N problems (what
  `socp_proximity` runs; N is the number of poses of one shape pair in a `PairSet` call);
* ``clarabel``: one `clarabel.DefaultSolver` built and solved per problem (Clarabel has no
  batched interface), at its default tolerances;
* ``clarabel update``: one solver built once, then ``update(A, b)`` + ``solve`` per problem
  (the cheapest per-problem path Clarabel offers; the sparsity pattern is fixed per pair);
* ``clarabel update + newton``: that, then `newton_refine` on the batch of its solutions
  (the like-for-like replacement of the NumPy method),

and the accuracy ``max |α̂ - α̂_ref|`` of the NumPy method, of Clarabel at its default
tolerances and of Clarabel + Newton, with ``α̂_ref`` from Clarabel at tight tolerances
(1e-12). Each time is the best of ``--repeats`` runs.

    .venv/bin/python benchmarks/bench_socp.py [--sizes 1 10 100 1000] [--repeats 3]
        [--pairs capsule-box ...]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import clarabel
import numpy as np
import scipy.sparse as sp
from bench_dcol import bench_shapes  # the same shapes (run as a script from benchmarks/)

from cwbp_planner.collision.conic import normalised_problem
from cwbp_planner.collision.newton import newton_refine
from cwbp_planner.collision.rotations import random_rotations
from cwbp_planner.collision.socp import SocpSolution, solve_socp

_DEFAULT_PAIRS = ["sphere-box", "capsule-box", "ellipsoid-ellipsoid", "box-polytope"]


def _problems(shape_a, shape_b, n: int, seed: int = 0) -> tuple:
    """``(c, G (N, m, n), h (N, m), n_lp, n_soc)`` of N random poses, normalised."""
    rng = np.random.default_rng(seed)
    kappa = shape_a.size + shape_b.size
    u = rng.normal(size=(n, 3))
    dhat = kappa * u / np.linalg.norm(u, axis=1, keepdims=True)
    ra, rb = random_rotations(rng, n), random_rotations(rng, n)
    return normalised_problem(shape_a, shape_b, ra, rb, dhat)[:5]


def _numpy(c, g, h, n_lp, n_soc) -> np.ndarray:
    sol, _ = newton_refine(c, g, h, n_lp, n_soc, solve_socp(c, g, h, n_lp, n_soc, tol=1e-9))
    return sol.z[:, 3]


class _Clarabel:
    """Clarabel on the same problems; ``A`` keeps the batch's union sparsity pattern."""

    def __init__(self, c, g, h, n_lp, n_soc, tol: float | None) -> None:
        self.c, self.g, self.h = c, g, h
        self.cones = [clarabel.NonnegativeConeT(n_lp)] + [clarabel.SecondOrderConeT(4)] * n_soc
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        self.settings.presolve_enable = False  # data updates need the problem as given
        if tol is not None:
            self.settings.tol_gap_abs = self.settings.tol_gap_rel = self.settings.tol_feas = tol
        self.p = sp.csc_matrix((g.shape[2], g.shape[2]))
        mask = np.any(g != 0.0, axis=0)  # (m, n)
        pattern = sp.csc_matrix(mask.astype(float))
        self.rows, self.cols = (
            pattern.indices,
            np.repeat(np.arange(mask.shape[1]), np.diff(pattern.indptr)),
        )
        self.indptr = pattern.indptr

    def matrix(self, k: int) -> sp.csc_matrix:
        data = self.g[k][self.rows, self.cols]
        return sp.csc_matrix((data, self.rows, self.indptr), shape=self.g.shape[1:])

    def _alpha(self, sol) -> float:
        if str(sol.status) not in ("Solved", "AlmostSolved"):
            raise RuntimeError(f"clarabel: {sol.status}")
        return sol.x[3]

    def one_by_one(self) -> np.ndarray:
        out = np.empty(self.g.shape[0])
        for k in range(self.g.shape[0]):
            solver = clarabel.DefaultSolver(
                self.p, self.c, self.matrix(k), self.h[k], self.cones, self.settings
            )
            out[k] = self._alpha(solver.solve())
        return out

    def updated(self) -> SocpSolution:
        """All problems through one solver and ``update``: primal, slack, dual (N, ·)."""
        z, s, lam = [], [], []
        solver = clarabel.DefaultSolver(
            self.p, self.c, self.matrix(0), self.h[0], self.cones, self.settings
        )
        for k in range(self.g.shape[0]):
            if k:
                solver.update(A=self.g[k][self.rows, self.cols], b=self.h[k])
            sol = solver.solve()
            self._alpha(sol)
            z.append(sol.x), s.append(sol.s), lam.append(sol.z)
        iters = np.zeros(self.g.shape[0], dtype=int)
        return SocpSolution(np.array(z), np.array(s), np.array(lam), iters)

    def updated_refined(self, n_lp: int, n_soc: int) -> SocpSolution:
        return newton_refine(self.c, self.g, self.h, n_lp, n_soc, self.updated())[0]


def _best(fn: Callable[[], np.ndarray], repeats: int) -> tuple[float, np.ndarray]:
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[1, 10, 100, 1000])
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats (best is kept)")
    parser.add_argument("--pairs", nargs="*", default=_DEFAULT_PAIRS, help="e.g. capsule-box")
    args = parser.parse_args()
    shapes = bench_shapes()
    header = [
        "pair",
        "N",
        "numpy µs/problem",
        "clarabel µs/problem",
        "clarabel update µs/problem",
        "clarabel update + newton µs/problem",
        "numpy max err α̂",
        "clarabel max err α̂",
        "clarabel + newton max err α̂",
    ]
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join(["---", "---:"] + ["---:"] * (len(header) - 2)) + "|")
    for pair in args.pairs:
        name_a, name_b = pair.split("-")
        for n in args.sizes:
            prob = _problems(shapes[name_a], shapes[name_b], n)
            cl = _Clarabel(*prob, tol=None)
            t_np, a_np = _best(lambda prob=prob: _numpy(*prob), args.repeats)
            t_cl, a_cl = _best(cl.one_by_one, args.repeats)
            t_up, s_up = _best(cl.updated, args.repeats)
            t_rf, s_rf = _best(lambda cl=cl, p=prob: cl.updated_refined(*p[3:]), args.repeats)
            ref = _Clarabel(*prob, tol=1e-12).one_by_one()
            np.testing.assert_allclose(s_up.z[:, 3], a_cl, atol=1e-6)  # update: same problems
            us = 1e6 / n
            err = [np.abs(a - ref).max() for a in (a_np, a_cl, s_rf.z[:, 3])]
            print(
                f"| {pair} | {n} | {t_np * us:.0f} | {t_cl * us:.0f} | {t_up * us:.0f} "
                f"| {t_rf * us:.0f} | " + " | ".join(f"{e:.1e}" for e in err) + " |"
            )


if __name__ == "__main__":
    main()
