"""`cwbp_gym.clikit`: subcommands in declaration order, errors as exit codes, no traceback."""

from __future__ import annotations

import argparse

import pytest

from cwbp_gym.clikit import CommandLine
from cwbp_gym.errors import DatasetError


def _kit(catch_interrupt: bool = False) -> CommandLine:
    cli = CommandLine("prog", "A test program.", catch_interrupt=catch_interrupt)

    def _arguments(p: argparse.ArgumentParser) -> None:
        p.add_argument("what", help="what to do: ok, fail or stop")

    @cli.command("run", help="run it", description="Run it, in detail.", arguments=_arguments)
    def _run(args: argparse.Namespace) -> int:
        if args.what == "fail":
            raise DatasetError("x.h5: broken")
        if args.what == "stop":
            raise KeyboardInterrupt
        return 3

    @cli.command("noop", help="do nothing", description="Nothing.")
    def _noop(args: argparse.Namespace) -> int:
        return 0

    return cli


def test_declaration_order_help_and_exit_codes(capsys) -> None:
    cli = _kit()
    assert [c.name for c in cli.commands] == ["run", "noop"]
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert "Run it, in detail." in sub.choices["run"].format_help()
    assert "run it" in parser.format_help() and "do nothing" in parser.format_help()
    assert cli.main(["run", "ok"]) == 3 and cli.main(["noop"]) == 0
    assert cli.main(["run", "fail"]) == 2
    assert capsys.readouterr().err == "prog run: error: x.h5: broken\n"
    with pytest.raises(SystemExit):
        cli.main(["nothing"])


def test_interrupts_and_duplicates(capsys) -> None:
    with pytest.raises(KeyboardInterrupt):
        _kit().main(["run", "stop"])
    assert _kit(catch_interrupt=True).main(["run", "stop"]) == 130
    assert capsys.readouterr().err == "prog run: interrupted\n"
    with pytest.raises(ValueError, match="declared twice"):
        _kit().command("noop", help="again", description="Again.")(lambda args: 0)
