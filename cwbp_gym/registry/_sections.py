"""Simple testbed sections: start and spawn, confinement, robot overrides, camera view."""

from __future__ import annotations

from typing import Any

import numpy as np

from cwbp_gym.registry import _parse as P
from cwbp_gym.registry.types import (
    ConfinementSpec,
    NominalStart,
    RenderView,
    SpawnDomain,
    Station,
)
from cwbp_gym.robot import g1


def start_spawn(data: dict, ctx: P.Ctx, domain: tuple) -> tuple[NominalStart, SpawnDomain]:
    st, sc = P.table(data, "start", ctx), ctx.at("start")
    P.check_keys(st, sc, {"base_xy"}, {"yaw", "ground_z"})
    xy = P.array(st, "base_xy", sc, (2,))
    start = NominalStart(
        base_xy=(float(xy[0]), float(xy[1])),
        yaw=P.number(st, "yaw", sc, 0.0),
        ground_z=P.number(st, "ground_z", sc, 0.0),
    )
    sp, spc = P.table(data, "spawn", ctx), ctx.at("spawn")
    P.check_keys(sp, spc, {"x", "y"}, set())
    spawn = SpawnDomain(x=P.interval(sp, "x", spc), y=P.interval(sp, "y", spc))
    if not spawn.contains(start.base_xy):
        raise spc.error(f"nominal start {start.base_xy} lies outside the spawn domain")
    for xy in spawn.corners():
        if not all(domain[0][i] <= xy[i] <= domain[1][i] for i in (0, 1)):
            raise spc.error(f"spawn corner {xy} lies outside the testbed domain")
    return start, spawn


def confinement(t: dict[str, Any], ctx: P.Ctx, domain: tuple) -> ConfinementSpec:
    P.check_keys(t, ctx, {"stations"}, {"direction", "stance", "paper_value"})
    direction = P.unit(P.array(t, "direction", ctx, (3,), [1.0, 0.0, 0.0]), ctx.at("direction"))
    if not np.allclose(direction, [1.0, 0.0, 0.0]):
        raise ctx.at("direction").error("only travel along +x is supported")
    stance = P.table(t, "stance", ctx, {})
    for j in stance:
        if j not in g1.JOINT_NAMES:
            raise ctx.at("stance").error(P.unknown_name("joint", j, g1.JOINT_NAMES))
        P.number(stance, j, ctx.at("stance"))
    stations = []
    for i, s in enumerate(P.table_list(t, "stations", ctx)):
        c = ctx.at("stations").at(i)
        P.check_keys(s, c, {"x", "ground_z"}, set())
        x = P.number(s, "x", c)
        if not domain[0][0] <= x <= domain[1][0]:
            raise c.at("x").error(f"station x = {x} lies outside the domain")
        stations.append(Station(x=x, ground_z=P.number(s, "ground_z", c)))
    if not stations:
        raise ctx.at("stations").error("give at least one station")
    ref = P.number(t, "paper_value", ctx, positive=True) if "paper_value" in t else None
    return ConfinementSpec(
        direction=tuple(direction.tolist()),  # type: ignore[arg-type]
        stance={j: float(v) for j, v in stance.items()},
        stations=tuple(stations),
        paper_value=ref,
    )


def joint_limits(t: dict[str, Any], ctx: P.Ctx) -> dict[str, tuple[float, float]]:
    P.check_keys(t, ctx, set(), {"joint_limits"})
    limits = P.table(t, "joint_limits", ctx, {})
    out = {}
    for j in limits:
        if j not in g1.JOINT_NAMES:
            raise ctx.at("joint_limits").error(P.unknown_name("joint", j, g1.JOINT_NAMES))
        out[j] = P.interval(limits, j, ctx.at("joint_limits"))
    return out


def view(t: dict[str, Any], ctx: P.Ctx, domain: tuple) -> RenderView:
    P.check_keys(t, ctx, set(), {"lookat", "distance", "azimuth", "elevation"})
    centre = (domain[0] + domain[1]) / 2.0
    return RenderView(
        lookat=tuple(P.array(t, "lookat", ctx, (3,), centre.tolist()).tolist()),  # type: ignore[arg-type]
        distance=P.number(t, "distance", ctx, 4.0, positive=True),
        azimuth=P.number(t, "azimuth", ctx, 135.0),
        elevation=P.number(t, "elevation", ctx, -20.0),
    )
