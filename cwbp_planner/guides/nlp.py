"""IPOPT with constraint screening: the NLP behind Stages 1-2.

``min f(z)  s.t.  lbg ≤ g(z) ≤ ubg  (always imposed)  and  s_k(z) ≥ 0  (screened rows)``

Most Stage-1/2 inequalities (region faces and reachability facets at every control point,
self-collision pairs) are far from active. Each solve imposes only the rows of a
`RowFamily` whose slack is below ``margin`` at the current point; after it converges,
every row is checked and the violated or nearly active ones are added, and the solve is
repeated, warm-started from the primal-dual solution with the new rows' duals at zero,
until no row is violated. The result satisfies *every* row, and IPOPT factorises a
KKT system a fraction of the full size.

The Hessian of the Lagrangian is ``hess_lag``: exact for ``f`` and ``g`` (SX) and, for a
family of callback rows (DCOL has first derivatives only), the family's own ``hessian``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp

from cwbp_planner.guides.types import SolveStats


@dataclass
class RowFamily:
    """Screened rows ``s(z) ≥ 0``: ``slack(z) -> (m,)`` in numpy and ``expr(z, rows)``, the
    CasADi MX column of the slacks of ``rows``."""

    name: str
    slack: Callable[[np.ndarray], np.ndarray]
    expr: Callable[[ca.MX, np.ndarray], ca.MX]
    size: int
    labels: list[str] = field(default_factory=list)  # per row, for diagnostics
    margin: float | None = None  # screening margin of this family (None: the solve's)
    #: ``hessian(z, lam, rows)``: Σ lam_k ∇²s_k (nz, nz) as MX, where ``expr`` rows have no
    #: second derivatives (a callback); None: no curvature (exact for linear rows).
    hessian: Callable[[ca.MX, ca.MX, np.ndarray], ca.MX] | None = None


def linear_family(
    name: str, G: sp.csr_matrix, h: np.ndarray, labels: list[str] | None = None
) -> RowFamily:
    """Rows ``G z ≤ h`` as a family (slack ``h − G z`` [m])."""
    G, h = sp.csr_matrix(G), np.asarray(h, float)

    def expr(z: ca.MX, rows: np.ndarray) -> ca.MX:
        sub = G[rows].tocsc()
        sub.sort_indices()
        pattern = ca.Sparsity(len(rows), G.shape[1], sub.indptr.tolist(), sub.indices.tolist())
        M = ca.DM(pattern, sub.data)
        return ca.DM(h[rows]) - ca.mtimes(M, z)

    return RowFamily(name, lambda z: h - G @ z, expr, G.shape[0], labels or [])


@dataclass
class NLP:
    """``z`` (SX), objective ``f``, always-imposed rows ``lbg ≤ g ≤ ubg``, bounds
    ``lbz ≤ z``, screened ``families``."""

    z: ca.SX
    f: ca.SX
    g: ca.SX
    lbg: np.ndarray
    ubg: np.ndarray
    lbz: np.ndarray
    families: list[RowFamily]
    active: dict[str, np.ndarray] = field(default_factory=dict)  # family -> row indices


@dataclass
class Solution:
    z: np.ndarray
    lam_g: dict[str, np.ndarray]  # "g" and family -> multipliers of their active rows
    lam_z: np.ndarray
    stats: SolveStats


def _exact_hessian(nlp: NLP) -> ca.Function:
    """``(z, lam_f, lam_g) -> ∇²(lam_f f + lam_gᵀ g)`` of the SX part."""
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nlp.g.numel())
    H = ca.hessian(lam_f * nlp.f + ca.dot(lam_g, nlp.g), nlp.z)[0]
    return ca.Function("hess_sx", [nlp.z, lam_f, lam_g], [H])


def _hess_lag(nlp: NLP, exact: ca.Function, rows: list[np.ndarray]) -> ca.Function:
    """IPOPT's Hessian of the Lagrangian: the SX part plus the families' ``hessian``."""
    ng = nlp.g.numel()
    x, lam_f = ca.MX.sym("x", nlp.z.numel()), ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ng + sum(len(r) for r in rows))
    H = exact(x, lam_f, lam_g[:ng])
    k = ng
    for fam, r in zip(nlp.families, rows, strict=True):
        if fam.hessian is not None and len(r):
            H = H + fam.hessian(x, lam_g[k : k + len(r)], r)
        k += len(r)
    return ca.Function(
        "hess_lag",
        [x, ca.MX.sym("p", 0), lam_f, lam_g],
        [ca.triu(H)],
        ["x", "p", "lam:f", "lam:g"],
        ["triu:hess:gamma:x:x"],
    )


def solve(
    nlp: NLP,
    z0: np.ndarray,
    *,
    options: dict,
    warm_options: dict,
    margin: float,
    max_rounds: int,
    warm: Solution | None = None,
    stage: str = "stage1",
) -> Solution:
    """Solve ``nlp`` from ``z0`` (or ``warm``) with screening (see the module docstring);
    ``options`` are IPOPT options (``warm_options`` added to them when warm-starting: from
    ``warm`` or in a later screening round), ``margin`` the slack [row units] below which a row is
    imposed. Returns the last solve's solution; its stats sum over the rounds."""
    z = np.asarray(z0, float)
    for fam in nlp.families:
        if fam.name not in nlp.active:
            nlp.active[fam.name] = np.flatnonzero(fam.slack(z) < (fam.margin or margin))
    lam = dict(warm.lam_g) if warm is not None else {}
    lam_z = warm.lam_z if warm is not None else np.zeros(len(z))
    zm = ca.MX.sym("z", nlp.z.numel())
    fun = ca.Function("fg", [nlp.z], [nlp.f, nlp.g])
    exact = _exact_hessian(nlp)
    total_iter, t0, status, rounds, sol = 0, time.perf_counter(), "", 0, None
    for _ in range(max_rounds):
        rounds += 1
        f_mx, g_mx = fun(zm)
        rows = [nlp.active[fam.name] for fam in nlp.families]
        parts = [g_mx] + [
            fam.expr(zm, r) for fam, r in zip(nlp.families, rows, strict=True) if len(r)
        ]
        n_scr = sum(len(r) for r in rows)
        opts = {
            "hess_lag": _hess_lag(nlp, exact, rows),
            "print_time": False,
            **{f"ipopt.{k}": v for k, v in options.items()},
        }
        if lam:
            opts.update({f"ipopt.{k}": v for k, v in warm_options.items()})
        solver = ca.nlpsol(stage, "ipopt", {"x": zm, "f": f_mx, "g": ca.vertcat(*parts)}, opts)
        lam0 = [lam.get("g", np.zeros(nlp.g.numel()))]
        for fam, r in zip(nlp.families, rows, strict=True):
            prev = lam.get(fam.name, {})
            lam0.append(np.array([prev.get(int(k), 0.0) for k in r]))
        inf = np.full(n_scr, np.inf)
        res = solver(
            x0=z,
            lbx=nlp.lbz,
            lam_x0=lam_z,
            lam_g0=np.concatenate(lam0),
            lbg=np.concatenate([nlp.lbg, np.zeros(n_scr)]),
            ubg=np.concatenate([nlp.ubg, inf]),
        )
        st = solver.stats()
        total_iter += int(st.get("iter_count", 0))
        status = str(st.get("return_status"))
        z, lam_z = np.asarray(res["x"]).ravel(), np.asarray(res["lam_x"]).ravel()
        lam = _duals(nlp, rows, np.asarray(res["lam_g"]).ravel())
        sol = (z, float(res["f"]))
        if not st.get("success", False) or not _screen_in(nlp, z, margin):
            break
    assert sol is not None
    stats = SolveStats(
        status=status,
        success=status == "Solve_Succeeded",
        iterations=total_iter,
        time=time.perf_counter() - t0,
        objective=sol[1],
        extra={
            "rounds": rounds,
            **{f"rows_{f.name}": len(nlp.active[f.name]) for f in nlp.families},
            **{f"all_{f.name}": f.size for f in nlp.families},
        },
    )
    lam_out = {"g": lam["g"], **{k: v for k, v in lam.items() if k != "g"}}
    return Solution(z, lam_out, lam_z, stats)


def _duals(nlp: NLP, rows: list[np.ndarray], lam_all: np.ndarray) -> dict:
    """IPOPT's constraint duals split into the always-imposed rows ("g") and, per
    screened family, {row index: dual}."""
    lam = {"g": lam_all[: nlp.g.numel()]}
    k = nlp.g.numel()
    for fam, r in zip(nlp.families, rows, strict=True):
        lam[fam.name] = dict(zip(r.tolist(), lam_all[k : k + len(r)].tolist(), strict=True))
        k += len(r)
    return lam


def _screen_in(nlp: NLP, z: np.ndarray, margin: float) -> bool:
    """Add the screened-out rows that are violated or nearly active at ``z`` (slack below
    a quarter of their margin) to the imposed set; True when one of them is violated
    (the NLP must be solved again)."""
    violated = False
    for fam in nlp.families:
        s = fam.slack(z)
        new = np.setdiff1d(np.flatnonzero(s < (fam.margin or margin) / 4), nlp.active[fam.name])
        violated |= bool(np.any(s[new] < -1e-7)) if len(new) else False
        nlp.active[fam.name] = np.union1d(nlp.active[fam.name], new)
    return violated
