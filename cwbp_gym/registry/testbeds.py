"""Read and validate one testbed file (``registry/testbeds/<Name>.toml``; format in
``registry/README.md``)."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from cwbp_gym.registry import _parse as P
from cwbp_gym.registry import _sections as S
from cwbp_gym.registry import geometry as G
from cwbp_gym.registry.location import NAME_PATTERN
from cwbp_gym.registry.types import (
    FLOOR,
    FRAME_GROUPS,
    ContactSurface,
    FreeRegion,
    Obstacle,
    Testbed,
)

_TOP = {
    "name",
    "description",
    "default_friction",
    "domain",
    "start",
    "spawn",
    "obstacles",
    "confinement",
}
_TOP_OPT = {"surfaces", "regions", "robot", "view", "overlaps_allowed"}
_GREY = (0.62, 0.6, 0.56, 1.0)


def parse_testbed(path: Path) -> Testbed:
    """The `Testbed` defined by ``path``; `RegistryError` on any fault."""
    data, digest = P.read_toml(path)
    ctx = P.Ctx(path)
    P.check_keys(data, ctx, _TOP, _TOP_OPT)
    name = P.string(data, "name", ctx)
    if name != path.stem:
        raise ctx.at("name").error(f"{name!r} differs from the file name {path.stem!r}")
    if not NAME_PATTERN.match(name):
        raise ctx.at("name").error(
            f"{name!r} is not a testbed name (a letter, then letters, digits or '_': it "
            "becomes the env id G1ConfinedTrack-<name>-v0)"
        )
    mu = P.number(data, "default_friction", ctx, positive=True)
    domain = _domain(P.table(data, "domain", ctx), ctx.at("domain"))
    obstacles = _obstacles(P.table(data, "obstacles", ctx), ctx.at("obstacles"), mu)
    allowed = _overlaps_allowed(data, ctx, obstacles)
    _check_overlaps(obstacles, allowed, ctx.at("obstacles"))
    _check_support(obstacles, ctx.at("obstacles"))
    surfaces = _surfaces(P.table(data, "surfaces", ctx, {}), ctx.at("surfaces"), obstacles, mu)
    obstacles = _obstacle_friction(obstacles, surfaces, ctx.at("surfaces"))
    regions = _regions(P.table(data, "regions", ctx, {}), ctx.at("regions"), obstacles, domain)
    start, spawn = S.start_spawn(data, ctx, domain)
    return Testbed(
        name=name,
        description=P.string(data, "description", ctx),
        path=path,
        definition_hash=digest,
        domain=domain,
        floor_friction=surfaces_friction(surfaces, FLOOR, mu),
        obstacles=tuple(obstacles.values()),
        surfaces=surfaces,
        regions=regions,
        spawn=spawn,
        start=start,
        confinement=S.confinement(P.table(data, "confinement", ctx), ctx.at("confinement"), domain),
        joint_limits=S.joint_limits(P.table(data, "robot", ctx, {}), ctx.at("robot")),
        view=S.view(P.table(data, "view", ctx, {}), ctx.at("view"), domain),
    )


def _domain(t: dict[str, Any], ctx: P.Ctx) -> tuple[np.ndarray, np.ndarray]:
    P.check_keys(t, ctx, {"lo", "hi"}, set())
    lo, hi = P.array(t, "lo", ctx, (3,)), P.array(t, "hi", ctx, (3,))
    if not np.all(lo < hi):
        raise ctx.error(f"lo {lo.tolist()} must be below hi {hi.tolist()} on every axis")
    return lo, hi


def _obstacles(t: dict[str, Any], ctx: P.Ctx, mu: float) -> dict[str, Obstacle]:
    out: dict[str, Obstacle] = {}
    for name, spec in t.items():
        c = ctx.at(name)
        if name == FLOOR:
            raise c.error(f"{FLOOR!r} is reserved for the ground plane")
        if not isinstance(spec, dict):
            raise c.error("must be a table")
        kind = P.string(spec, "kind", c)
        common = {"kind", "pos", "rpy", "rgba", "friction"}
        pos = P.array(spec, "pos", c, (3,))
        rot = G.rpy_to_matrix(tuple(P.array(spec, "rpy", c, (3,), [0.0, 0.0, 0.0])))
        size = profile = length = None
        if kind == "box":
            P.check_keys(spec, c, {"kind", "pos", "size"}, common)
            size = P.array(spec, "size", c, (3,))
            if np.any(size <= 0):
                raise c.at("size").error(f"extents must be > 0, got {size.tolist()}")
            local = G.box_local_vertices(size)
        elif kind == "prism":
            P.check_keys(spec, c, {"kind", "pos", "profile", "length"}, common)
            profile = P.array(spec, "profile", c, (None, 2))
            length = P.number(spec, "length", c, positive=True)
            if not G.polygon_is_convex(profile):
                raise c.at("profile").error("profile polygon is not convex (or is degenerate)")
            local = G.prism_local_vertices(profile, length)
        else:
            raise c.at("kind").error(f"unknown obstacle kind {kind!r}; valid: ['box', 'prism']")
        verts = P.frozen(pos + local @ rot.T)
        a, b = G.hull_halfspaces(verts, verts.mean(axis=0))
        rgba = tuple(P.array(spec, "rgba", c, (4,), _GREY).tolist())
        out[name] = Obstacle(
            name=name,
            kind=kind,
            pos=pos,
            rotation=P.frozen(rot),
            size=size,
            profile=profile,
            length=length,
            vertices=verts,
            A=P.frozen(a),
            b=P.frozen(b),
            friction=P.number(spec, "friction", c, mu, positive=True),
            rgba=rgba,  # type: ignore[arg-type]
        )
    if not out:
        raise ctx.error("a testbed needs at least one obstacle")
    return out


def _overlaps_allowed(data: dict, ctx: P.Ctx, obstacles: dict[str, Obstacle]) -> set:
    pairs = data.get("overlaps_allowed", [])
    c = ctx.at("overlaps_allowed")
    if not isinstance(pairs, list):
        raise c.error("must be a list of [name, name] pairs")
    for pair in pairs:
        if not (isinstance(pair, list) and len(pair) == 2 and set(pair) <= set(obstacles)):
            raise c.error(f"{pair!r} is not a pair of obstacle names; valid: {sorted(obstacles)}")
    return {frozenset(p) for p in pairs}


def _check_overlaps(obstacles: dict[str, Obstacle], allowed: set, ctx: P.Ctx) -> None:
    for o1, o2 in combinations(obstacles.values(), 2):
        if frozenset((o1.name, o2.name)) in allowed:
            continue
        if G.interiors_intersect(o1.A, o1.b, o2.A, o2.b):
            raise ctx.error(
                f"obstacles {o1.name!r} and {o2.name!r} overlap (list the pair in "
                "overlaps_allowed if intended)"
            )


def _check_support(obstacles: dict[str, Obstacle], ctx: P.Ctx) -> None:
    """Warn about obstacles reaching below the ground (z < 0) and about obstacles resting on
    nothing: supported are those reaching the ground and, in turn, those touching a
    supported one (a door's header on its side walls)."""
    low = {n: float(o.vertices[:, 2].min()) for n, o in obstacles.items()}
    for n, z in low.items():
        if z < -G.TOL:
            ctx.at(n).warn(f"reaches z = {z:.3f} m, below the ground (z = 0)")
    supported = {n for n, z in low.items() if z <= G.TOL}
    grew = True
    while grew:
        grew = False
        for n, o in obstacles.items():
            if n not in supported and any(
                G.touching(o.A, o.b, obstacles[s].A, obstacles[s].b) for s in supported
            ):
                supported.add(n)
                grew = True
    for n in sorted(set(obstacles) - supported):
        ctx.at(n).warn(
            f"floats free of any support: its lowest point is at z = {low[n]:.3f} m and it "
            "touches neither the ground nor an obstacle standing on it"
        )


def _surfaces(
    t: dict[str, Any], ctx: P.Ctx, obstacles: dict[str, Obstacle], mu: float
) -> dict[str, ContactSurface]:
    out: dict[str, ContactSurface] = {}
    for name, spec in t.items():
        c = ctx.at(name)
        if not isinstance(spec, dict):
            raise c.error("must be a table")
        P.check_keys(spec, c, {"obstacle"}, {"face", "vertices", "normal", "friction"})
        on = P.string(spec, "obstacle", c)
        if on != FLOOR and on not in obstacles:
            raise c.at("obstacle").error(P.unknown_name("obstacle", on, {FLOOR, *obstacles}))
        if "face" in spec:
            if on == FLOOR or "vertices" in spec:
                raise c.error("give 'face' (obstacles only) or 'vertices' + 'normal', not both")
            normal = P.unit(P.array(spec, "face", c, (3,)), c.at("face"))
            obs = obstacles[on]
            verts = G.face_polygon(obs.A, obs.b, obs.vertices, normal)
            if verts is None:
                raise c.at("face").error(f"obstacle {on!r} has no face with normal {normal}")
        else:
            verts = P.array(spec, "vertices", c, (None, 3))
            normal = P.unit(P.array(spec, "normal", c, (3,)), c.at("normal"))
            verts = _check_polygon(verts, normal, c)
            _check_on_face(verts, normal, on, obstacles, c)
        out[name] = ContactSurface(
            name=name,
            obstacle=on,
            vertices=P.frozen(verts),
            normal=normal,
            friction=P.number(spec, "friction", c, mu, positive=True),
        )
    return out


def _check_polygon(verts: np.ndarray, normal: np.ndarray, c: P.Ctx) -> np.ndarray:
    if len(verts) < 3:
        raise c.at("vertices").error("a polygon needs at least 3 vertices")
    _, n_fit, resid = G.polygon_plane(verts)
    if resid > G.TOL:
        raise c.at("vertices").error(f"polygon is not planar (off-plane by {resid:.2e} m)")
    if np.linalg.norm(np.cross(n_fit, normal)) > 1e-6:
        raise c.at("normal").error(f"normal {normal} is not perpendicular to the polygon")
    if n_fit @ normal < 0:
        verts = verts[::-1]
    if not G.polygon_is_convex(verts @ G.plane_basis(normal).T):
        raise c.at("vertices").error("polygon is not convex (or is degenerate)")
    return verts


def _check_on_face(
    verts: np.ndarray, normal: np.ndarray, on: str, obstacles: dict[str, Obstacle], c: P.Ctx
) -> None:
    if on == FLOOR:
        if np.abs(verts[:, 2]).max() > G.TOL or normal[2] < 1 - 1e-9:
            raise c.error("a floor surface must lie on z = 0 with normal [0, 0, 1]")
        return
    obs = obstacles[on]
    rows = np.flatnonzero(np.linalg.norm(obs.A - normal, axis=1) < 1e-6)
    inside = np.all(verts @ obs.A.T <= obs.b + G.TOL)
    if (
        len(rows) == 0
        or not inside
        or np.abs(verts @ obs.A[rows[0]] - obs.b[rows[0]]).max() > G.TOL
    ):
        raise c.error(f"polygon does not lie on a face of obstacle {on!r} with normal {normal}")


def surfaces_friction(surfaces: dict[str, ContactSurface], obstacle: str, default: float) -> float:
    """The friction of ``obstacle``'s surfaces (they agree once loaded), else ``default``."""
    mus = {s.friction for s in surfaces.values() if s.obstacle == obstacle}
    return mus.pop() if mus else default


def _obstacle_friction(
    obstacles: dict[str, Obstacle], surfaces: dict[str, ContactSurface], ctx: P.Ctx
) -> dict[str, Obstacle]:
    from dataclasses import replace

    for on in {s.obstacle for s in surfaces.values()}:
        mus = {s.name: s.friction for s in surfaces.values() if s.obstacle == on}
        if len(set(mus.values())) > 1:
            raise ctx.error(f"surfaces on {on!r} disagree on friction {mus} (one geom each)")
        if on in obstacles:
            obstacles[on] = replace(obstacles[on], friction=next(iter(mus.values())))
    return obstacles


def _regions(
    t: dict[str, Any], ctx: P.Ctx, obstacles: dict[str, Obstacle], domain: tuple
) -> tuple[FreeRegion, ...]:
    out = []
    for name, spec in t.items():
        c = ctx.at(name)
        if not isinstance(spec, dict):
            raise c.error("must be a table")
        P.check_keys(spec, c, {"groups"}, {"lo", "hi", "A", "b"})
        groups = P.string_list(spec, "groups", c)
        bad = sorted(set(groups) - set(FRAME_GROUPS))
        if bad or not groups:
            raise c.at("groups").error(
                f"unknown frame group(s) {bad}; valid: {sorted(FRAME_GROUPS)}"
            )
        if "lo" in spec or "hi" in spec:
            if "A" in spec or "b" in spec:
                raise c.error("give a box (lo, hi) or halfspaces (A, b), not both")
            lo, hi = P.array(spec, "lo", c, (3,)), P.array(spec, "hi", c, (3,))
            a, b = np.vstack([np.eye(3), -np.eye(3)]), np.concatenate([hi, -lo])
        else:
            a = P.array(spec, "A", c, (None, 3))
            b = P.array(spec, "b", c, (len(a),))
        verts, bounded = G.boxed_vertices(a, b)
        if not G.has_interior(verts):
            raise c.error("region is empty (or flat): its halfspaces leave no volume")
        if not bounded:
            raise c.error("region is unbounded")
        if np.any(verts < domain[0] - G.TOL) or np.any(verts > domain[1] + G.TOL):
            raise c.error("region extends outside the testbed domain")
        for o in obstacles.values():
            if G.interiors_intersect(a, b, o.A, o.b):
                raise c.error(f"region is not free: it intersects obstacle {o.name!r}")
        out.append(
            FreeRegion(name=name, A=P.frozen(a), b=P.frozen(b), groups=groups, vertices=verts)
        )
    return tuple(out)
