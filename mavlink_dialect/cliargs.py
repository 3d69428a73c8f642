"""Command-line helpers shared by ``autopilot``, ``sitl`` and ``gcs``.

:class:`CliParser` reports a bad option in one line and exits with code 2, and takes
values such as ``-28,13,-23`` as values, not options (as argparse does from Python 3.13).
The ``*_arg`` functions are argparse types with readable messages.  :class:`UsageError` is
the error of options that parse but do not go together (exit code 2, as a bad option).
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from typing import Any, NoReturn


class UsageError(ValueError):
    """Command-line options that do not go together: printed as one line, exit code 2."""


class CliParser(argparse.ArgumentParser):
    """argparse that prints ``prog: error: message`` on one line and exits 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\.?\d")

    def error(self, message: str) -> NoReturn:
        """Print the error on one line and exit with code 2."""
        self.exit(2, f"{self.prog}: error: {message}\n")


def floats_arg(count: int, unit: str) -> Callable[[str], tuple[float, ...]]:
    """Argparse type for ``count`` comma-separated finite numbers."""

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(p) for p in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {count} comma-separated numbers ({unit}), got {text!r}") from None
        if len(values) != count or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(
                f"expected {count} comma-separated finite numbers ({unit}), got {text!r}")
        return values

    parse.__name__ = f"{count} numbers"
    return parse


def finite_float_arg(text: str) -> float:
    """Argparse type for one finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def positive_float_arg(text: str) -> float:
    """Argparse type for a finite number > 0."""
    value = finite_float_arg(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def nonnegative_float_arg(text: str) -> float:
    """Argparse type for a finite number >= 0."""
    value = finite_float_arg(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def angle_deg_arg(limit_deg: float) -> Callable[[str], float]:
    """Argparse type for an angle in ``[-limit_deg, limit_deg]`` degrees (a finite number)."""

    def parse(text: str) -> float:
        value = finite_float_arg(text)
        if not -limit_deg <= value <= limit_deg:
            raise argparse.ArgumentTypeError(
                f"must be within -{limit_deg:g}..{limit_deg:g} deg, got {text!r}")
        return value

    parse.__name__ = "angle"
    return parse


def int_arg(noun: str, rule: str, low: int, high: int | None = None) -> Callable[[str], int]:
    """Argparse type for an integer in ``[low, high]``: "not NOUN: 'x'", "RULE, got N"."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {noun}: {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{rule}, got {value}")
        return value

    return parse


seed_arg = int_arg("an integer", "a seed must be >= 0", 0)
"""Argparse type for a random seed: an integer >= 0."""
port_arg = int_arg("a port number", "port must be 0..65535", 0, 65535)
"""Argparse type for a port number 0..65535."""
system_id_arg = int_arg("a system id", "system id must be 1..255", 1, 255)
"""Argparse type for a MAVLink system id 1..255 (0 is the broadcast id)."""


def describe(parser: argparse.ArgumentParser, description: str, example: str) -> None:
    """Give ``parser`` a description and one example, printed as written (``--help``)."""
    parser.description = description
    parser.epilog = f"example:\n  {example}"
    parser.formatter_class = argparse.RawDescriptionHelpFormatter


def describe_subcommands(sub: Any, examples: dict[str, str], prefix: str = "") -> None:
    """Describe every subcommand of ``sub`` (and theirs) by its help and ``examples[name]``.

    A subcommand without a description gets its one-line help as one; nested subcommands
    are looked up as ``"parent child"``.  A subcommand with no example is left without.
    """
    helps = {a.dest: a.help for a in sub._choices_actions}
    for name, parser in sub.choices.items():
        key = f"{prefix}{name}"
        text = parser.description or (helps.get(name) or "")
        if text:
            text = text[0].upper() + text[1:] + ("" if text.endswith(".") else ".")
        if key in examples:
            describe(parser, text, examples[key])
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                describe_subcommands(action, examples, prefix=f"{key} ")
