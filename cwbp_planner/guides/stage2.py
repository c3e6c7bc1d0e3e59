"""Stage 2 (paper §IV-B, eq. 6-8): Stage 1 plus self-collision avoidance of the proxies.

The proxies of paper Fig. 4a (`cwbp_gym.robot.PROXY_SET`: torso capsule, palm, knee and
ankle spheres) ride on the planning frames: a proxy's origin at a control point is the
frame's control point plus its offset, turned by the torso's yaw (the guide's frames are
points; the torso is upright, so the capsule axis is world z). For every proxy self pair
and every control-point index, ``α(β) ≥ 1`` (DCOL, eq. 6: the pair must be scaled by α
to touch) through `cwbp_planner.collision.ProximityCallback` with its exact Jacobian.

The problem is Stage 1's, warm-started from Stage 1's primal-dual solution, the new
duals zero (paper: "heuristically zero-pad the dual variables of the SCA constraint").
DCOL pairs are screened like the other rows (`cwbp_planner.guides.nlp`): a pair enters when its
α is below ``1 + alpha_margin``; the result satisfies every pair. DCOL gives first
derivatives only; IPOPT's Hessian gets the pairs' curvature from `PairHessian` (forward
differences of the exact gradients). ``dcol_samples > 0`` also imposes α ≥ 1 at interior
times of every segment (points of the curve are affine in its control points), closing
the gaps the paper's control-point constraint leaves.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from cwbp_gym import bezier
from cwbp_gym.errors import PlanInfeasible
from cwbp_gym.robot import PROXY_SET
from cwbp_gym.robot.collision_model import Capsule as ProxyCapsule
from cwbp_planner.collision import Capsule, PairSet, ProximityCallback, Shape, Sphere
from cwbp_planner.guides import nlp
from cwbp_planner.guides.stage1 import GuideConfig, GuideProblem
from cwbp_planner.guides.types import KinematicGuide


@dataclass(frozen=True)
class Proxy:
    """A Stage-2 proxy: its planning frame, offset (3,) [m] in the upright torso frame
    and DCOL shape (capsule axis body z)."""

    name: str
    frame: str
    offset: np.ndarray
    shape: Shape


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def proxies(frames: tuple[str, ...], yaw: float) -> tuple[dict[str, Proxy], list[tuple[str, str]]]:
    """The proxies on ``frames`` and their self pairs (both proxies present)."""
    R = yaw_matrix(yaw)
    out = {}
    for p in PROXY_SET.primitives:
        if p.parent not in frames:
            continue
        if isinstance(p, ProxyCapsule):
            axis = np.subtract(p.b, p.a)
            if abs(axis[0]) > 1e-9 or abs(axis[1]) > 1e-9:
                raise ValueError(f"proxy {p.name}: capsule axis must be the frame's z")
            shape: Shape = Capsule(p.radius, p.length)
        else:
            shape = Sphere(p.radius)
        out[p.name] = Proxy(p.name, p.parent, R @ np.asarray(p.centre, float), shape)
    pairs = [(a, b) for a, b in PROXY_SET.self_pairs if a in out and b in out]
    return out, pairs


class PairHessian(ca.Callback):
    """``(positions (3n, 1), lam (P, 1)) -> Σ_k lam_k ∇²α_k`` (3n, 3n) w.r.t. the positions
    of ``n`` bodies, by forward differences (step ``h`` [m]) of DCOL's exact gradients,
    symmetrised; each pair on its own copy of its two bodies, so that 7 batched
    evaluations give every pair's 6x6 block."""

    def __init__(
        self, name: str, shapes: list[Shape], pairs: np.ndarray, rot: np.ndarray, h: float = 1e-6
    ) -> None:
        ca.Callback.__init__(self)
        self.n, self.pairs, self.h = len(shapes), np.asarray(pairs), h
        twins = [shapes[i] for ab in self.pairs for i in ab]
        self.ps = PairSet(twins, [(2 * k, 2 * k + 1) for k in range(len(self.pairs))])
        self.rot = np.repeat(rot[None], len(twins), axis=0)
        idx = 3 * self.pairs[:, :, None] + np.arange(3)  # (P, 2, 3) coordinates
        flat = idx.reshape(len(self.pairs), 6)
        self.rows = np.repeat(flat, 6, axis=1).ravel()  # (P·36,) row of each block entry
        self.cols = np.tile(flat, (1, 6)).ravel()
        key = self.cols * (3 * self.n) + self.rows
        uniq, self.slot = np.unique(key, return_inverse=True)  # column-major nonzero order
        m = 3 * self.n
        self.sparsity = ca.Sparsity.triplet(m, m, (uniq % m).tolist(), (uniq // m).tolist())
        self.construct(name, {})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def _grad(self, x: np.ndarray) -> np.ndarray:
        r = self.ps.evaluate(x.reshape(-1, 3), self.rot)
        return np.concatenate([r.grad_pos_a, r.grad_pos_b], axis=1)  # (P, 6)

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(3 * self.n if i == 0 else len(self.pairs), 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return self.sparsity

    def eval(self, arg: list[ca.DM]) -> list[ca.DM]:
        pos = np.asarray(arg[0]).reshape(self.n, 3)
        lam = np.asarray(arg[1]).ravel()
        x = pos[self.pairs].reshape(-1, 6)  # (P, 6): p_a, p_b
        blocks = np.empty((len(self.pairs), 6, 6))
        g0 = self._grad(x)
        for d in range(6):
            y = x.copy()
            y[:, d] += self.h
            blocks[:, :, d] = (self._grad(y) - g0) / self.h
        blocks = 0.5 * (blocks + blocks.transpose(0, 2, 1)) * lam[:, None, None]
        data = np.zeros(self.sparsity.nnz())
        np.add.at(data, self.slot, blocks.transpose(0, 2, 1).ravel())  # entry (row, col)
        return [ca.DM(self.sparsity, data)]


class ProxyPairs:
    """Every (proxy pair, control-point index) of a problem, deduplicated, and optionally
    ``samples`` interior times per segment (points of the curves: affine in the control
    points too): bodies (B) with positions ``X(z)`` (B, 3) and pairs (P, 2) of bodies."""

    def __init__(self, problem: GuideProblem, yaw: float, samples: int = 0) -> None:
        self.proxies, self.names = proxies(problem.frames, yaw)
        ch = problem.chains
        d = ch.degree
        weights = bezier.bernstein(d, np.arange(1, samples + 1) / (samples + 1))  # (k, d + 1)
        bodies: dict[tuple, int] = {}
        exprs: list[ca.SX] = []
        const: list[bool] = []
        pairs: dict[tuple[int, int], tuple[int, int]] = {}

        def body(name: str, s: int, j: int) -> int:
            f = self.proxies[name].frame
            ids = ch.ids[f][s]
            if j <= d or len(set(ids.tolist())) == 1:  # a control point (or a fixed frame)
                k = int(ids[min(j, d)])
                key, x, c = (name, k), ch.points[f][k], ch.const[f][k] is not None
            else:  # interior sample j - d of segment s
                w = weights[j - d - 1]
                key = (name, "t", s, j)
                x = sum(float(w[i]) * ch.points[f][int(ids[i])] for i in range(d + 1))
                c = all(ch.const[f][int(k)] is not None for k in ids)
            if key not in bodies:
                bodies[key] = len(bodies)
                exprs.append(x + ca.DM(self.proxies[name].offset))
                const.append(c)
            return bodies[key]

        for s in range(len(problem.grid.phase_of)):
            for j in range(d + 1 + samples):
                for a, b in self.names:
                    pairs.setdefault((body(a, s, j), body(b, s, j)), (s, j))
        self.bodies = [k[0] for k in bodies]  # proxy name per body
        self.pairs = np.array(list(pairs), dtype=int).reshape(-1, 2)
        self.where = np.array(list(pairs.values()), dtype=int).reshape(-1, 2)  # (s, j ≤ d: cp)
        self.const = np.array(const)
        pos = exprs
        self.positions = ca.Function("proxy_positions", [problem.nlp.z], [ca.horzcat(*pos).T])
        self.shapes = [self.proxies[n].shape for n in self.bodies]
        self.pair_set = PairSet(self.shapes, self.pairs)
        self.rotations = np.repeat(yaw_matrix(yaw)[None], len(self.bodies), axis=0)  # (B, 3, 3)
        self.yaw_rotation = yaw_matrix(yaw)
        X = ca.vec(ca.horzcat(*pos))  # (3B, 1): body k in rows 3k..3k+2
        z = problem.nlp.z
        self.jacobian = ca.Function("J", [z], [ca.jacobian(X, z)])(np.zeros(z.numel()))  # (3B, nz)
        self._callbacks: list[ca.Callback] = []  # kept alive while solvers use them

    def alpha(self, z: np.ndarray) -> np.ndarray:
        """α* (P,) at decision vector ``z``."""
        return self.pair_set.evaluate(np.asarray(self.positions(z)), self.rotations).alpha

    def labels(self) -> list[str]:
        return [
            f"{self.bodies[a]}-{self.bodies[b]} s{s} j{j}"
            for (a, b), (s, j) in zip(self.pairs, self.where, strict=True)
        ]

    def family(self, alpha_min: float, margin: float, curvature: bool = True) -> nlp.RowFamily:
        """``α(z) − alpha_min ≥ 0`` as a screened family, pairs of two constant bodies out."""
        free = ~(self.const[self.pairs[:, 0]] & self.const[self.pairs[:, 1]])

        def slack(z: np.ndarray) -> np.ndarray:
            return np.where(free, self.alpha(z) - alpha_min, np.inf)

        def expr(zm: ca.MX, rows: np.ndarray) -> ca.MX:
            used = np.unique(self.pairs[rows])
            local = {int(b): k for k, b in enumerate(used)}
            cb = ProximityCallback(
                f"dcol{len(self._callbacks)}",
                [self.shapes[b] for b in used],
                [(local[int(a)], local[int(b)]) for a, b in self.pairs[rows]],
            )
            self._callbacks.append(cb)
            X = self.positions(zm)  # (B, 3)
            pos = ca.vec(X[used.tolist(), :].T)
            rot = ca.DM(
                np.concatenate([self.rotations[b].T.ravel() for b in used])
            )  # vec(R) column-major
            return cb(pos, rot) - alpha_min

        def hessian(zm: ca.MX, lam: ca.MX, rows: np.ndarray) -> ca.MX:
            used = np.unique(self.pairs[rows])
            local = np.searchsorted(used, self.pairs[rows])
            cb = PairHessian(
                f"dcol_hess{len(self._callbacks)}",
                [self.shapes[b] for b in used],
                local,
                self.yaw_rotation,
            )
            self._callbacks.append(cb)
            coords = (3 * used[:, None] + np.arange(3)).ravel()
            J = self.jacobian[coords.tolist(), :]  # (3n, nz) constant
            X = self.positions(zm)
            Hp = cb(ca.vec(X[used.tolist(), :].T), lam)
            return ca.mtimes(J.T, ca.mtimes(Hp, J))

        return nlp.RowFamily(
            "dcol",
            slack,
            expr,
            len(self.pairs),
            self.labels(),
            margin=margin,
            hessian=hessian if curvature else None,
        )


def solve_stage2(problem: GuideProblem, cfg: GuideConfig, yaw: float) -> KinematicGuide:
    """Stage 2 from Stage 1's solution (``problem.solutions["stage1"]``)."""
    warm = problem.solutions["stage1"]
    pp = ProxyPairs(problem, yaw, cfg.dcol_samples)
    base = problem.nlp
    nlp2 = nlp.NLP(
        base.z,
        base.f,
        base.g,
        base.lbg,
        base.ubg,
        base.lbz,
        [*base.families, pp.family(cfg.alpha_min, cfg.alpha_margin, cfg.dcol_curvature)],
        active={k: v.copy() for k, v in base.active.items()},
    )
    sol = nlp.solve(
        nlp2,
        warm.z,
        options=cfg.ipopt(),
        warm_options=cfg.ipopt_warm(),
        margin=cfg.screen_margin,
        max_rounds=cfg.max_rounds,
        warm=warm,
        stage="stage2",
    )
    problem.solutions["stage2"] = sol
    if not sol.stats.success:
        raise PlanInfeasible(f"IPOPT: {sol.stats.status}", stage="stage2")
    return problem.guide(sol.z)
