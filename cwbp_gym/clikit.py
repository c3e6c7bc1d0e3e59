"""The one way both package CLIs (``cwbp-gym``, ``cwbp-planner``) declare subcommands.

A `CommandLine` holds the subcommands in declaration order (the order ``--help`` lists
them); each is a run function ``(args) -> exit code`` registered with `CommandLine.command`,
with an optional function that adds its arguments to its parser::

    cli = CommandLine("cwbp-gym", "Confined-space G1 testbeds, datasets and envs.")

    def _render_arguments(p: argparse.ArgumentParser) -> None:
        p.add_argument("name", help="testbed name")

    @cli.command("render-testbed", help="one line for the COMMAND list",
                 description="the subcommand's --help text", arguments=_render_arguments)
    def _render(args: argparse.Namespace) -> int:
        from cwbp_gym.scenes import render_testbed  # heavy imports inside the run function

        print(render_testbed(args.name, ...))
        return 0

`CommandLine.main` parses ``argv``, runs the subcommand and returns its exit code; a
`CwbpError` becomes ``PROG COMMAND: error: MESSAGE`` on stderr and exit code 2 (no
traceback). With ``catch_interrupt``, Ctrl-C becomes ``PROG COMMAND: interrupted`` and
exit code 130.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from cwbp_gym.errors import CwbpError

__all__ = ["CommandLine", "Run", "Subcommand"]

Run = Callable[[argparse.Namespace], int]
Arguments = Callable[[argparse.ArgumentParser], None]

_RUN = "_subcommand_run"  # Namespace attribute holding the chosen subcommand's run function


@dataclass(frozen=True, kw_only=True)
class Subcommand:
    """One subcommand: ``name``, its line in the COMMAND list (``help``), its ``--help``
    text (``description``), the function adding its arguments and the one running it."""

    name: str
    help: str
    description: str
    run: Run
    arguments: Arguments | None = None


class CommandLine:
    """A program's subcommands and its entry point `main`."""

    def __init__(self, prog: str, description: str, *, catch_interrupt: bool = False) -> None:
        self.prog = prog
        self.description = description
        self.catch_interrupt = catch_interrupt
        self._commands: dict[str, Subcommand] = {}

    @property
    def commands(self) -> tuple[Subcommand, ...]:
        """The subcommands in declaration order."""
        return tuple(self._commands.values())

    def command(
        self, name: str, *, help: str, description: str, arguments: Arguments | None = None
    ) -> Callable[[Run], Run]:
        """Decorator registering a run function as subcommand ``name`` (ValueError if taken)."""

        def register(run: Run) -> Run:
            if name in self._commands:
                raise ValueError(f"{self.prog}: subcommand {name!r} is declared twice")
            self._commands[name] = Subcommand(
                name=name, help=help, description=description, run=run, arguments=arguments
            )
            return run

        return register

    def build_parser(self) -> argparse.ArgumentParser:
        """The argument parser with every subcommand (their ``arguments`` functions run here)."""
        parser = argparse.ArgumentParser(prog=self.prog, description=self.description)
        sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
        for c in self._commands.values():
            p = sub.add_parser(c.name, help=c.help, description=c.description)
            if c.arguments is not None:
                c.arguments(p)
            p.set_defaults(**{_RUN: c.run})
        return parser

    def main(self, argv: Sequence[str] | None = None) -> int:
        """Parse ``argv`` (default ``sys.argv[1:]``), run the subcommand, return its exit code
        (2 on a `CwbpError`, 130 on Ctrl-C with ``catch_interrupt``)."""
        args = self.build_parser().parse_args(argv)
        try:
            return int(getattr(args, _RUN)(args))
        except CwbpError as exc:
            print(f"{self.prog} {args.command}: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            if not self.catch_interrupt:
                raise
            print(f"{self.prog} {args.command}: interrupted", file=sys.stderr)
            return 130
