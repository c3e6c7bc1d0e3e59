"""Stage-3 pass 1 with exact QP steps: the CSQP's QP solved to optimality by HPIPM (an
interior-point method on the optimal-control structure, casadi's ``hpipm`` conic plugin)
in place of mim-solvers' ADMM, inside a Python SQP loop, against mim-solvers' own
iterations from the same start (the IK reference and quasi-static torques, no collision
pairs). Both are measured by one function: the cost, the l1 norm of the dynamics gaps
(the initial state's included) and the l1 constraint violation of the multiple-shooting
iterate. Prints markdown tables.

    OMP_NUM_THREADS=1 CWBP_SOLVER_THREADS=1 .venv/bin/python benchmarks/bench_exact_qp.py \
        [--sequence hole_step_over] [--mim 60] [--sqp 20] [--search filter|merit]

``--qp-only``: one QP (the iterate after 5 mim-solvers iterations), solved by ADMM with the
shipped 50 and with 300 iterations and by HPIPM, each with its time, objective and largest
violation of the QP's own constraints. The Python loop takes the HPIPM step, then
backtracks (halving, down to 1/512) under a filter on (cost, gaps + violation) like
mim-solvers', or an l1 merit with its weight above the QP's largest multiplier.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before libgomp loads (pinocchio, crocoddyl)

import casadi as ca
import numpy as np
import scipy.sparse as sp

from cwbp_gym.registry import load_sequence, load_testbed
from cwbp_planner.pipeline import pipeline_config
from cwbp_planner.pipeline.baselines import build_guide
from cwbp_planner.pipeline.plan import stage3_setup
from cwbp_planner.stage3.csqp import build_shooting_problem, make_solver

INF = 1e10  # HPIPM's stand-in for an unbounded row


def bounds(model, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A knot's constraint values g and bounds (lb, ub), ``(ng,)`` each."""
    return np.array(data.g), np.array(model.g_lb), np.array(model.g_ub)


def measure(shooting, xs, us) -> tuple[float, float, float]:
    """Cost, l1 gaps (x0 included) and l1 constraint violation of ``(xs, us)``."""
    cost = shooting.calc(xs, us)
    state = shooting.runningModels[0].state
    gaps = np.abs(state.diff(xs[0], shooting.x0)).sum()
    viol = 0.0
    models = [*shooting.runningModels, shooting.terminalModel]
    datas = [*shooting.runningDatas, shooting.terminalData]
    for k, (m, d) in enumerate(zip(models, datas, strict=True)):
        if k < len(us):
            gaps += np.abs(state.diff(xs[k + 1], d.xnext)).sum()
        if m.ng:
            g, lb, ub = bounds(m, d)
            viol += np.maximum(0.0, np.maximum(lb - g, g - ub)).sum()
    return float(cost), float(gaps), float(viol)


class StructuredQP:
    """The QP of one CSQP iteration at the derivatives in ``shooting``'s datas, in HPIPM's
    ordering: z = [dx0 du0 dx1 du1 ... dxN], rows [gap0 con0 gap1 con1 ... conN], with
    gap_k: Fx dx_k + Fu du_k − dx_{k+1} = −f_{k+1} and con_k: lb − g ≤ Gx dx + Gu du ≤ ub − g;
    dx0 = f_0 as a box. Every block is stored dense, so the sparsity (and HPIPM's
    structure detection, ~30 s) is the same at every iteration."""

    def __init__(self, shooting, fs: list[np.ndarray]) -> None:
        running = list(zip(shooting.runningModels, shooting.runningDatas, strict=True))
        self.N = len(running)
        self.nx, self.nu = running[0][1].Fx.shape[1], running[0][1].Fu.shape[1]
        nx, nu, N = self.nx, self.nu, self.N
        step = nx + nu
        n = N * step + nx
        hb, g = [], np.zeros(n)
        blocks, identity, lba, uba, ngs, r = [], [], [], [], [], 0
        for k, (m, d) in enumerate(running):
            hb.append(np.block([[d.Lxx, d.Lxu], [d.Lxu.T, d.Luu]]))
            g[k * step : k * step + nx], g[k * step + nx : (k + 1) * step] = d.Lx, d.Lu
            blocks.append((r, k * step, np.hstack([d.Fx, d.Fu])))
            identity.append((r, (k + 1) * step))
            lba.append(-fs[k + 1])
            uba.append(-fs[k + 1])
            r += nx
            ngs.append(m.ng)
            if m.ng:
                gk, lb, ub = bounds(m, d)
                blocks.append(
                    (r, k * step, np.hstack([d.Gx.reshape(m.ng, -1), d.Gu.reshape(m.ng, -1)]))
                )
                lba.append(lb - gk)
                uba.append(ub - gk)
                r += m.ng
        m, d = shooting.terminalModel, shooting.terminalData
        hb.append(np.array(d.Lxx))
        g[N * step :] = d.Lx
        ngs.append(m.ng)
        if m.ng:
            gk, lb, ub = bounds(m, d)
            blocks.append((r, N * step, d.Gx.reshape(m.ng, -1)))
            lba.append(lb - gk)
            uba.append(ub - gk)
            r += m.ng
        rows, cols, vals = [], [], []
        for r0, c0, b in blocks:
            i, j = np.indices(b.shape)
            rows.append((i + r0).ravel())
            cols.append((j + c0).ravel())
            vals.append(np.where(b == 0.0, 1e-300, b).ravel())  # keep the structural zeros
        for r0, c0 in identity:  # HPIPM wants the next state's -I diagonal
            rows.append(np.arange(r0, r0 + nx))
            cols.append(np.arange(c0, c0 + nx))
            vals.append(-np.ones(nx))
        self.A = sp.csc_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, n)
        )
        self.H = sp.block_diag(hb, format="csc")
        self.g, self.ngs = g, ngs
        self.lba, self.uba = np.concatenate(lba), np.concatenate(uba)
        self.lbx, self.ubx = np.full(n, -np.inf), np.full(n, np.inf)
        self.lbx[:nx] = self.ubx[:nx] = fs[0]
        self.gap_rows = np.zeros(r, bool)
        for r0, _ in identity:
            self.gap_rows[r0 : r0 + nx] = True

    def split(self, z: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        step = self.nx + self.nu
        dxs = [z[k * step : k * step + self.nx] for k in range(self.N + 1)]
        dus = [z[k * step + self.nx : (k + 1) * step] for k in range(self.N)]
        return dxs, dus

    def report(self, z: np.ndarray) -> tuple[float, float, float]:
        """The QP objective at ``z`` and its largest violation of the gap rows and of the
        constraint rows and the box."""
        az = self.A @ z
        viol = np.maximum(0.0, np.maximum(self.lba - az, az - self.uba))
        box = np.maximum(0.0, np.maximum(self.lbx - z, z - self.ubx)).max()
        obj = 0.5 * z @ (self.H @ z) + self.g @ z
        return (
            float(obj),
            float(viol[self.gap_rows].max()),
            float(max(viol[~self.gap_rows].max(), box)),
        )


def casadi_matrix(m: sp.spmatrix) -> ca.DM:
    m = m.tocsc()
    m.sort_indices()
    pattern = ca.Sparsity(m.shape[0], m.shape[1], m.indptr.tolist(), m.indices.tolist())
    return ca.DM(pattern, m.data)


class Hpipm:
    """casadi's HPIPM conic for the (fixed) structure of a `StructuredQP`."""

    def __init__(self, qp: StructuredQP, mode: str = "speed", iter_max: int = 50) -> None:
        opts = {
            "N": qp.N,
            "nx": [qp.nx] * (qp.N + 1),
            "nu": [qp.nu] * qp.N + [0],
            "ng": qp.ngs,
            "inf": INF,
            "hpipm": {
                "mode": mode,
                "iter_max": iter_max,
                "res_g_max": 1e-6,
                "res_b_max": 1e-8,
                "res_d_max": 1e-8,
                "res_m_max": 1e-8,
            },
            "error_on_fail": False,
        }
        h, a = casadi_matrix(qp.H), casadi_matrix(qp.A)
        t0 = time.perf_counter()
        self.solver = ca.conic("qp", "hpipm", {"h": h.sparsity(), "a": a.sparsity()}, opts)
        self.setup = time.perf_counter() - t0

    def solve(self, qp: StructuredQP) -> tuple[np.ndarray, np.ndarray, int, float]:
        """Primal z, constraint multipliers, IPM iterations, seconds."""
        t0 = time.perf_counter()
        sol = self.solver(
            h=casadi_matrix(qp.H),
            g=qp.g,
            a=casadi_matrix(qp.A),
            lba=np.clip(qp.lba, -INF, INF),
            uba=np.clip(qp.uba, -INF, INF),
            lbx=np.clip(qp.lbx, -INF, INF),
            ubx=np.clip(qp.ubx, -INF, INF),
        )
        seconds = time.perf_counter() - t0
        iters = int(self.solver.stats().get("iter_count", -1))
        return np.array(sol["x"]).ravel(), np.array(sol["lam_a"]).ravel(), iters, seconds


def linearise(solver, xs, us) -> StructuredQP:
    solver.setCandidate(xs, us, False)
    solver.calc(True)
    return StructuredQP(solver.problem, [np.array(f) for f in solver.fs])


def sqp(shooting, solver, xs, us, iterations: int, search: str, hpipm: Hpipm | None = None):
    """The Python SQP loop with HPIPM steps from ``(xs, us)``: the last iterate, one row per
    iteration, and the HPIPM solver (its structure detected once, for the next call)."""
    state = shooting.runningModels[0].state
    rows, mu, filt = [], 10.0, []
    t_start = time.perf_counter()
    for it in range(iterations):
        qp = linearise(solver, xs, us)
        hpipm = hpipm or Hpipm(qp)
        z, lam, qp_iters, qp_time = hpipm.solve(qp)
        dxs, dus = qp.split(z)
        c0, gaps0, viol0 = measure(shooting, xs, us)
        filt = filt or [(c0, gaps0 + viol0)]
        mu = max(mu, 1.1 * float(np.abs(lam).max()))
        slope = float(qp.g @ z) - mu * (gaps0 + viol0)
        alpha = 1.0
        while alpha >= 1.0 / 512:
            xt = [np.array(state.integrate(x, alpha * dx)) for x, dx in zip(xs, dxs, strict=True)]
            ut = [u + alpha * du for u, du in zip(us, dus, strict=True)]
            c1, gaps1, viol1 = measure(shooting, xt, ut)
            if search == "filter":
                ok = all(c1 < cf or gaps1 + viol1 < hf for cf, hf in filt)
            else:
                ok = c1 + mu * (gaps1 + viol1) <= c0 + mu * (gaps0 + viol0) + 1e-4 * alpha * min(
                    slope, 0.0
                )
            if ok:
                break
            alpha *= 0.5
        else:
            alpha, (c1, gaps1, viol1) = 0.0, (c0, gaps0, viol0)
        if alpha > 0.0:
            xs, us = xt, ut
            filt.append((c1, gaps1 + viol1))
        rows.append((it, alpha, qp_iters, qp_time, c1, gaps1, viol1, time.perf_counter() - t_start))
        cells = [f"{alpha:.4f}", qp_iters, f"{qp_time:.2f}", f"{c1:.4g}", f"{gaps1:.3g}"]
        cells += [f"{viol1:.3g}", f"{rows[-1][-1]:.0f}"]
        print(f"| {it} | " + " | ".join(map(str, cells)) + " |", flush=True)
    return xs, us, rows, hpipm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequence", default="hole_step_over")
    ap.add_argument("--mim", type=int, default=60, help="mim-solvers iterations to trace")
    ap.add_argument("--sqp", type=int, default=20, help="iterations of the HPIPM loop")
    ap.add_argument("--search", choices=["filter", "merit"], default="filter")
    ap.add_argument("--qp-only", action="store_true")
    args = ap.parse_args()
    seq = load_sequence(args.sequence)
    cfg = pipeline_config("full", seq.testbed)
    tb = load_testbed(seq.testbed)
    xy = np.asarray(tb.start.base_xy, float)
    ctx, _, problem = stage3_setup(tb, seq, xy, cfg, build_guide(tb, seq, xy, cfg))
    ts = problem.knot_times(cfg.stage3.dt)
    xs0 = problem.seed_states(ts)
    shooting = build_shooting_problem(ctx, cfg.stage3, problem, ts)
    us0 = [np.array(u) for u in shooting.quasiStatic(xs0[:-1])]
    solver = make_solver(shooting, cfg.stage3)
    print(f"{args.sequence}, {len(ts)} knots, pass-1 problem, {os.cpu_count()} CPUs\n")

    if args.qp_only:
        solver.solve(xs0, us0, 5, False)
        xs, us = list(solver.xs), list(solver.us)
        qp = linearise(solver, xs, us)
        print("| QP solver | s | iterations | objective | gap rows | constraint rows |")
        print("|---|---|---|---|---|---|")
        for admm in (cfg.stage3.max_qp_iters, 300):
            solver.max_qp_iters = admm
            linearise(solver, xs, us)
            t0 = time.perf_counter()
            solver.computeDirection(True)
            seconds = time.perf_counter() - t0
            dx = [np.array(v, copy=True) for v in solver.dx]
            du = [np.array(v, copy=True) for v in solver.du]
            z = np.concatenate([np.concatenate([dx[k], du[k]]) for k in range(qp.N)] + [dx[qp.N]])
            obj, gap, con = qp.report(z)
            print(
                f"| ADMM | {seconds:.2f} | {admm} | {obj:.6g} | {gap:.1e} | {con:.1e} |", flush=True
            )
        hpipm = Hpipm(qp)
        z, _, iters, seconds = hpipm.solve(qp)
        obj, gap, con = qp.report(z)
        print(f"| HPIPM (speed) | {seconds:.2f} | {iters} | {obj:.6g} | {gap:.1e} | {con:.1e} |")
        print(f"\nHPIPM structure detection: {hpipm.setup:.1f} s (once per problem)")
        return

    print("mim-solvers (shipped pass-1 settings, one iteration per call):\n")
    print("| iteration | cost | gaps (l1) | violation (l1) | t [s] |")
    print("|---|---|---|---|---|")
    t0 = time.perf_counter()
    xs, us = xs0, us0
    for it in range(args.mim):
        solver.solve(xs, us, 1, False)
        xs, us = list(solver.xs), list(solver.us)
        c, gaps, viol = measure(shooting, xs, us)
        print(
            f"| {it} | {c:.4g} | {gaps:.3g} | {viol:.3g} | {time.perf_counter() - t0:.0f} |",
            flush=True,
        )
    print(f"\nHPIPM steps, {args.search} line search:\n")
    print(
        "| iteration | step | IPM iterations | QP [s] | cost | gaps (l1) | violation (l1) | t [s] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    sqp(shooting, solver, xs0, us0, args.sqp, args.search)


if __name__ == "__main__":
    main()
