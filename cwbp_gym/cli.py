"""``cwbp-gym``: the gym package's command line.

Each subcommand is registered by one small ``_add_<name>(subparsers)`` function listed in
`SUBCOMMANDS`; it sets ``func`` (called with the parsed arguments, returning an exit code).
Add a subcommand by writing such a function and appending it to `SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from cwbp_gym.errors import CwbpError

Registrar = Callable[[argparse._SubParsersAction], None]


def _run_testbeds(args: argparse.Namespace) -> int:
    from cwbp_gym.confinement import confinement
    from cwbp_gym.registry import list_sequences, list_testbeds, load_sequence, load_testbed

    rows = [("testbed", "C_r", "paper", "E_ca [m^2]", "A_ca [m^2]", "sequences")]
    for name in list_testbeds():
        c = confinement(load_testbed(name))
        seqs = []
        for s in list_sequences(name):
            seq = load_sequence(s)
            seqs.append(f"{s} ({seq.duration:g} s, {len(seq.phases)} phases)")
        rows.append(
            (name, f"{c.ratio:.2f}", f"{c.paper_value:.1f}", f"{c.e_ca:.3f}", f"{c.a_ca:.3f}",
             ", ".join(seqs) or "-")
        )  # fmt: skip
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    for r in rows:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=False)) + "  " + r[-1])
    return 0


def _add_testbeds(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "testbeds",
        help="list the testbeds, their confinement ratio C_r and their contact sequences",
        description="Table of the registry's testbeds: C_r = E_ca / A_ca computed from the "
        "geometry and the robot model (cwbp_gym.confinement), the paper's value, and the "
        "contact sequences defined on each.",
    )
    p.set_defaults(func=_run_testbeds)


def _run_render(args: argparse.Namespace) -> int:
    from cwbp_gym.scenes import render_testbed

    path = render_testbed(
        args.name, args.out, sequence=args.sequence, width=args.width, height=args.height
    )
    print(path)
    return 0


def _add_render_testbed(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render-testbed",
        help="render a testbed with the G1 at its nominal start to a PNG",
        description="Offscreen MuJoCo picture of a testbed (set MUJOCO_GL=egl or osmesa on "
        "machines without a display). With --sequence, each phase's contact targets and "
        "goals are drawn as ghost markers.",
    )
    p.add_argument("name", help="testbed name (see `cwbp-gym testbeds`)")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--sequence", default=None, help="contact sequence to draw (of this testbed)")
    p.add_argument("--width", type=int, default=960, help="image width [px] (default 960)")
    p.add_argument("--height", type=int, default=720, help="image height [px] (default 720)")
    p.set_defaults(func=_run_render)


#: Subcommand registrars, in the order `--help` lists them.
SUBCOMMANDS: list[Registrar] = [_add_testbeds, _add_render_testbed]
SUBCOMMANDS.append(__import__("cwbp_gym.cli_envs", fromlist=["register"]).register)
SUBCOMMANDS.append(__import__("cwbp_gym.cli_evaluate", fromlist=["register"]).register)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cwbp-gym",
        description="Confined-space G1 testbeds, reference-plan datasets and tracking envs.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for register in SUBCOMMANDS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``cwbp-gym``; returns the exit code (2 on a `CwbpError`)."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except CwbpError as exc:
        print(f"cwbp-gym {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
