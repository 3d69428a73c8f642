"""The command lines help: every argument and subcommand has help text, every ``gcs`` and
``sitl`` subcommand a description and an example, range checks give one line, and
contradictory options are refused (issue 12, "CLI rough edges")."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator

import pytest

from autopilot.cli import build_parser as autopilot_parser
from gcs.cli import build_parser as gcs_parser
from gcs.cli import main as gcs_main
from mavlink_dialect.__main__ import main as dialect_main
from sitl.cli import build_parser as sitl_parser

BUILDERS: dict[str, Callable[[], argparse.ArgumentParser]] = {
    "gcs": gcs_parser, "sitl": sitl_parser, "autopilot": autopilot_parser}


def _subcommands(parser: argparse.ArgumentParser
                 ) -> Iterator[tuple[str, argparse.ArgumentParser, str | None]]:
    """(name, parser, help) of every subcommand below ``parser``, nested ones too."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield sub.prog, sub, helps.get(name)
                yield from _subcommands(sub)


def _parsers(tool: str) -> list[argparse.ArgumentParser]:
    top = BUILDERS[tool]()
    return [top, *(p for _, p, _ in _subcommands(top))]


@pytest.mark.parametrize("tool", sorted(BUILDERS))
def test_every_argument_and_subcommand_has_help(tool: str) -> None:
    missing = []
    for parser in _parsers(tool):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                continue
            if not action.help or action.help == argparse.SUPPRESS:
                missing.append(f"{parser.prog} {'/'.join(action.option_strings) or action.dest}")
    missing += [prog for prog, _, text in _subcommands(BUILDERS[tool]()) if not text]
    assert not missing, missing


@pytest.mark.parametrize("tool", ["gcs", "sitl"])
def test_every_subcommand_has_a_description_and_an_example(tool: str) -> None:
    for prog, parser, _ in _subcommands(BUILDERS[tool]()):
        assert parser.description, prog
        assert parser.epilog and f"python -m {tool} " in parser.epilog, prog
        command = prog.split(" ", 1)[1]  # "gcs param set" -> "param set"
        example = parser.epilog.split("\n")[1].strip()
        assert example.startswith(f"python -m {tool} {command}"), (prog, example)
        assert example in parser.format_help(), prog  # printed as written, not refilled


@pytest.mark.parametrize(("tool", "argv"), [
    ("gcs", ["watch", "--system-id", "0"]),
    ("gcs", ["param", "list", "--system-id", "256"]),
    ("autopilot", ["--system-id", "0"]),
    ("sitl", ["serve", "--system-id", "0"]),
])
def test_system_id_out_of_range_is_one_line(tool: str, argv: list[str],
                                            capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        BUILDERS[tool]().parse_args(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "system id must be 1..255" in err, err


def test_fly_refuses_speed_without_realtime(capsys: pytest.CaptureFixture[str]) -> None:
    assert gcs_main(["fly", "paper-stabilization", "--speed", "2"]) == 2
    err = capsys.readouterr().err
    assert err == "gcs fly: error: --speed needs --realtime (lockstep runs as fast as possible)\n"


def test_fly_passes_speed_with_realtime_to_the_simulator() -> None:
    from gcs.cli import _stack_args

    args = gcs_parser().parse_args(["fly", "paper-stabilization", "--realtime", "--speed", "2"])
    sim, _ = _stack_args(args)
    assert sim[sim.index("--speed") + 1] == "2.0"
    sim, _ = _stack_args(gcs_parser().parse_args(["fly", "paper-stabilization", "--realtime"]))
    assert "--speed" not in sim


@pytest.mark.parametrize("argv", [["--bogus"], ["--check", "--clean"]])
def test_dialect_cli_errors_in_the_same_style(argv: list[str],
                                              capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        dialect_main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("mavlink_dialect: error: ") and err.count("\n") == 1, err
