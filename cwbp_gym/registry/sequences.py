"""Read and validate one contact-sequence file (``registry/sequences/<name>.toml``; format in
``registry/README.md``) against its testbed."""

from __future__ import annotations

from collections.abc import Callable, Collection
from pathlib import Path
from typing import Any

import numpy as np

from cwbp_gym.errors import RegistryError
from cwbp_gym.registry import _parse as P
from cwbp_gym.registry.types import (
    ContactTarget,
    Goal,
    KneeStyle,
    Phase,
    Sequence,
    Testbed,
)
from cwbp_gym.robot import g1

ON_SURFACE_TOL = 1e-3  # [m] a contact target must lie this close to its surface
SAME_POINT_TOL = 1e-3  # [m] a held contact and a goal it continues must agree this well
_TOP = {"name", "testbed", "description", "duration", "phases", "knee_styles"}
_TOP_OPT = {"default_knee_style", "source"}


def parse_sequence(
    path: Path, load_testbed: Callable[[str], Testbed], testbeds: Collection[str]
) -> Sequence:
    """The `Sequence` defined by ``path`` (its default knee style applied) on the testbed
    ``load_testbed`` gives; ``testbeds`` are the registry's testbed names."""
    data, digest = P.read_toml(path)
    ctx = P.Ctx(path)
    P.check_keys(data, ctx, _TOP, _TOP_OPT)
    name = P.string(data, "name", ctx)
    if name != path.stem:
        raise ctx.at("name").error(f"{name!r} differs from the file name {path.stem!r}")
    tb_name = testbed_of(data, ctx, testbeds)
    try:
        testbed = load_testbed(tb_name)
    except RegistryError as exc:
        raise ctx.at("testbed").error(f"testbed {tb_name!r} does not load: {exc}") from None
    styles = _knee_styles(P.table(data, "knee_styles", ctx), ctx.at("knee_styles"))
    default = P.string(data, "default_knee_style", ctx, next(iter(styles)))
    if default not in styles:
        raise ctx.at("default_knee_style").error(P.unknown_name("knee style", default, styles))
    phases = _phases(P.table_list(data, "phases", ctx), ctx.at("phases"), testbed)
    duration = P.number(data, "duration", ctx, positive=True)
    total = sum(p.duration for p in phases)
    if abs(total - duration) > 1e-9:
        raise ctx.at("duration").error(
            f"phase durations add up to {total:g} s, not the declared {duration:g} s"
        )
    seq = Sequence(
        name=name,
        testbed=testbed.name,
        description=P.string(data, "description", ctx),
        path=path,
        definition_hash=digest,
        duration=duration,
        phases=phases,
        knee_styles=styles,
        knee_style=default,
        raw_phases=phases,
    )
    return seq.with_knee_style(default)


def testbed_of(data: dict[str, Any], ctx: P.Ctx, testbeds: Collection[str]) -> str:
    """The sequence's ``testbed`` entry, checked against the registry's ``testbeds``."""
    name = P.string(data, "testbed", ctx)
    if name not in testbeds:
        raise ctx.at("testbed").error(P.unknown_name("testbed", name, testbeds))
    return name


def _knee_styles(t: dict[str, Any], ctx: P.Ctx) -> dict[str, KneeStyle]:
    out = {}
    for name, spec in t.items():
        c = ctx.at(name)
        if not isinstance(spec, dict):
            raise c.error("must be a table")
        P.check_keys(spec, c, {"description", "offset"}, set())
        off = P.array(spec, "offset", c, (3,))
        out[name] = KneeStyle(
            name=name,
            description=P.string(spec, "description", c),
            offset=tuple(off.tolist()),  # type: ignore[arg-type]
        )
    if not out:
        raise ctx.error("define at least one knee style")
    return out


def _frame(spec: dict[str, Any], c: P.Ctx) -> str:
    frame = P.string(spec, "frame", c)
    if frame not in g1.PLANNING_FRAMES:
        raise c.at("frame").error(P.unknown_name("planning frame", frame, g1.PLANNING_FRAMES))
    return frame


def _on_surface(spec: dict[str, Any], c: P.Ctx, testbed: Testbed) -> tuple[str, np.ndarray]:
    surface = P.string(spec, "surface", c)
    if surface not in testbed.surfaces:
        raise c.at("surface").error(
            P.unknown_name("surface", surface, testbed.surfaces, f" of testbed {testbed.name!r}")
        )
    pos = P.array(spec, "position", c, (3,))
    d = testbed.surfaces[surface].distance(pos)
    if d > ON_SURFACE_TOL:
        raise c.at("position").error(
            f"{pos.tolist()} is {d * 1e3:.1f} mm off surface {surface!r} (tolerance 1 mm)"
        )
    return surface, pos


def _phases(specs: list[dict[str, Any]], ctx: P.Ctx, testbed: Testbed) -> tuple[Phase, ...]:
    if not specs:
        raise ctx.error("a sequence needs at least one phase")
    phases: list[Phase] = []
    t = 0.0
    for i, spec in enumerate(specs):
        c = ctx.at(i)
        P.check_keys(spec, c, {"name", "duration", "contacts"}, {"hold", "goals"})
        contacts = []
        for k, cs in enumerate(P.table_list(spec, "contacts", c)):
            cc = c.at("contacts").at(k)
            P.check_keys(cs, cc, {"frame", "surface", "position"}, {"yaw"})
            frame = _frame(cs, cc)
            surface, pos = _on_surface(cs, cc, testbed)
            s = testbed.surfaces[surface]
            held = phases[-1].contact(frame) if phases else None
            contacts.append(
                ContactTarget(
                    frame=frame,
                    surface=surface,
                    position=pos,
                    normal=s.normal,
                    friction=s.friction,
                    yaw=P.number(cs, "yaw", cc, 0.0),
                    from_start=not phases or (held is not None and held.from_start),
                )
            )
        goals = []
        for k, gs in enumerate(P.table_list(spec, "goals", c)):
            gc = c.at("goals").at(k)
            P.check_keys(gs, gc, {"frame", "position"}, {"surface"})
            frame = _frame(gs, gc)
            if "surface" in gs:
                surface, pos = _on_surface(gs, gc, testbed)
            else:
                surface, pos = None, P.array(gs, "position", gc, (3,))
            goals.append(Goal(frame=frame, position=pos, surface=surface))
        hold = P.string_list(spec, "hold", c, [])
        for h in hold:
            _frame({"frame": h}, c.at("hold"))
        phase = Phase(
            index=i,
            name=P.string(spec, "name", c),
            duration=P.number(spec, "duration", c, positive=True),
            t_start=t,
            contacts=tuple(contacts),
            hold=hold,
            goals=tuple(goals),
        )
        _check_phase(phase, c)
        if phases:
            _check_continuity(phases[-1], phase, c)
        phases.append(phase)
        t += phase.duration
    return tuple(phases)


def _check_phase(phase: Phase, c: P.Ctx) -> None:
    names = [x.frame for x in phase.contacts] + list(phase.hold) + [g.frame for g in phase.goals]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise c.error(f"frame(s) {dup} listed more than once among contacts, hold and goals")
    if not any(x.frame in g1.FOOT_FRAMES for x in phase.contacts):
        raise c.error("no foot in contact: every phase needs a supporting foot")


def _check_continuity(prev: Phase, phase: Phase, c: P.Ctx) -> None:
    """Contacts do not slide; a new contact is the previous phase's goal on that surface."""
    for x in phase.contacts:
        held, goal = prev.contact(x.frame), prev.goal(x.frame)
        if held is not None:
            if (
                held.surface != x.surface
                or np.linalg.norm(held.position - x.position) > SAME_POINT_TOL
            ):
                raise c.error(f"{x.frame} is held in contact but moves from phase {prev.index}")
        elif goal is not None:
            if (
                goal.surface != x.surface
                or np.linalg.norm(goal.position - x.position) > SAME_POINT_TOL
            ):
                raise c.error(
                    f"{x.frame} contact differs from its goal in phase {prev.index} "
                    f"({goal.surface}, {goal.position.tolist()})"
                )
        else:
            raise c.error(
                f"{x.frame} comes into contact without a goal on {x.surface!r} "
                f"in phase {prev.index}"
            )
    for g in prev.goals:
        if g.surface is not None and phase.contact(g.frame) is None:
            raise c.error(
                f"phase {prev.index} moves {g.frame} onto {g.surface!r} "
                "but this phase does not hold it"
            )
