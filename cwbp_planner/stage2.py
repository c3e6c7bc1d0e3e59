"""Stage 2 (paper §IV-B, eq. 6-8): Stage 1 plus self-collision avoidance of the proxies.

The proxies of paper Fig. 4a (`cwbp_gym.robot.PROXY_SET`: torso capsule, palm, knee and
ankle spheres) ride on the planning frames: a proxy's origin at a control point is the
frame's control point plus its offset, turned by the torso's yaw (the guide's frames are
points; the torso is upright, so the capsule axis is world z). For every proxy self pair
and every control-point index, ``α(β) ≥ 1`` (DCOL, eq. 6: the pair must be scaled by α
to touch) through `cwbp_planner.collision.ProximityCallback` with its exact Jacobian.

The problem is Stage 1's, warm-started from Stage 1's primal-dual solution, the new
duals zero (paper: "heuristically zero-pad the dual variables of the SCA constraint").
DCOL pairs are screened like the other rows (`cwbp_planner.nlp`): a pair enters when its
α is below ``1 + alpha_margin``; the result satisfies every pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from cwbp_gym.errors import PlanInfeasible
from cwbp_gym.robot import PROXY_SET
from cwbp_gym.robot.collision_model import Capsule as ProxyCapsule
from cwbp_planner import nlp
from cwbp_planner.collision import Capsule, PairSet, ProximityCallback, Shape, Sphere
from cwbp_planner.guide import KinematicGuide
from cwbp_planner.stage1 import GuideConfig, GuideProblem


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


class ProxyPairs:
    """Every (proxy pair, control-point index) of a problem, deduplicated: bodies (B) with
    positions ``X(z)`` (B, 3) and pairs (P, 2) of body indices."""

    def __init__(self, problem: GuideProblem, yaw: float) -> None:
        self.proxies, self.names = proxies(problem.frames, yaw)
        ch = problem.chains
        bodies: dict[tuple[str, int], int] = {}
        pairs: dict[tuple[int, int], tuple[int, int, int]] = {}
        for s in range(len(problem.grid.phase_of)):
            for j in range(ch.degree + 1):
                for a, b in self.names:
                    ka, kb = (int(ch.ids[self.proxies[n].frame][s, j]) for n in (a, b))
                    ia = bodies.setdefault((a, ka), len(bodies))
                    ib = bodies.setdefault((b, kb), len(bodies))
                    pairs.setdefault((ia, ib), (s, j, len(pairs)))
        self.bodies = list(bodies)
        self.pairs = np.array(list(pairs), dtype=int).reshape(-1, 2)
        self.where = np.array([v[:2] for v in pairs.values()], dtype=int).reshape(-1, 2)  # (s, j)
        self.const = np.array(
            [ch.const[self.proxies[n].frame][k] is not None for n, k in self.bodies]
        )
        pos = [
            ch.points[self.proxies[n].frame][k] + ca.DM(self.proxies[n].offset)
            for n, k in self.bodies
        ]
        self.positions = ca.Function("proxy_positions", [problem.nlp.z], [ca.horzcat(*pos).T])
        self.shapes = [self.proxies[n].shape for n, _ in self.bodies]
        self.pair_set = PairSet(self.shapes, self.pairs)
        self.rotations = np.repeat(yaw_matrix(yaw)[None], len(self.bodies), axis=0)  # (B, 3, 3)
        self._callbacks: list[ProximityCallback] = []  # kept alive while solvers use them

    def alpha(self, z: np.ndarray) -> np.ndarray:
        """α* (P,) at decision vector ``z``."""
        return self.pair_set.evaluate(np.asarray(self.positions(z)), self.rotations).alpha

    def labels(self) -> list[str]:
        return [
            f"{self.bodies[a][0]}-{self.bodies[b][0]} s{s} j{j}"
            for (a, b), (s, j) in zip(self.pairs, self.where, strict=True)
        ]

    def family(self, alpha_min: float, margin: float) -> nlp.RowFamily:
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

        return nlp.RowFamily("dcol", slack, expr, len(self.pairs), self.labels(), margin=margin)


def solve_stage2(problem: GuideProblem, cfg: GuideConfig, yaw: float) -> KinematicGuide:
    """Stage 2 from Stage 1's solution (``problem.solutions["stage1"]``)."""
    warm = problem.solutions["stage1"]
    pp = ProxyPairs(problem, yaw)
    problem.proxy_pairs = pp  # type: ignore[attr-defined]
    base = problem.nlp
    nlp2 = nlp.NLP(
        base.z,
        base.f,
        base.g,
        base.lbg,
        base.ubg,
        base.lbz,
        [*base.families, pp.family(cfg.alpha_min, cfg.alpha_margin)],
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
