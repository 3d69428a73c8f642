"""Start-up (issue 15, item 3): what the command lines import before they do anything.

Building the parsers of ``python -m gcs``, ``python -m sitl`` and ``python -m autopilot``
(``--help``) imports no numpy, scipy, matplotlib, numba or zenoh; ``gcs fly`` plans its
flight and reaches the start of its children (the simulator's and the autopilot's
command lines) without numpy or the MAVLink bindings, which it imports while they start.
Each check runs in a fresh interpreter and reads its ``sys.modules``; the figures are in
bench/bench_start.py.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("numpy", "scipy", "matplotlib", "numba", "zenoh")


def _loaded_after(code: str, watch: tuple[str, ...] = HEAVY) -> list[str]:
    """The modules of ``watch`` (or their submodules) in ``sys.modules`` after *code*."""
    probe = (f"{code}\nimport json, sys\n"
             f"print(json.dumps([w for w in {watch!r} if any(m == w or m.startswith(w + '.') "
             f"for m in sys.modules)]))")
    r = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, check=False)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def _help_of(prog: str, *args: str) -> str:
    """Code that runs ``python -m PROG ARGS --help`` as the command line does."""
    argv = [prog, *args, "--help"]
    return (f"import runpy, sys\nsys.argv = {argv!r}\n"
            "try:\n    runpy.run_module(sys.argv[0], run_name='__main__')\n"
            "except SystemExit as exc:\n    assert exc.code == 0, exc.code")


@pytest.mark.parametrize(("prog", "args"), [
    ("gcs", ()), ("gcs", ("fly",)), ("gcs", ("param", "set")), ("gcs", ("bridge",)),
    ("sitl", ()), ("sitl", ("serve",)), ("sitl", ("montecarlo",)), ("autopilot", ()),
])
def test_help_imports_nothing_heavy(prog: str, args: tuple[str, ...]) -> None:
    assert _loaded_after(_help_of(prog, *args)) == []


def test_the_probe_sees_a_heavy_import() -> None:
    # The probe can fail: the in-process loop still imports numpy where it runs.
    assert _loaded_after("from sitl.simulation import simulate") == ["numpy"]


def test_the_full_parsers_import_nothing_heavy() -> None:
    code = ("from gcs.cli import build_parser as g\nfrom sitl.cli import build_parser as s\n"
            "from autopilot.cli import build_parser as a\ng(); s(); a()")
    assert _loaded_after(code) == []


def test_gcs_fly_reaches_its_children_before_numpy_and_the_bindings() -> None:
    # What main and run_fly do before the spawn: the parser of ``fly`` only, the plan, the
    # children's options, the launcher and the event loop; the simulator's options are
    # those of a simulator started in paper-stabilization's initial state.
    code = ("from gcs.cli import _run, build_parser\n"
            "from gcs.fly_plan import plan_flight, stack_args\n"
            "import sitl.processes, sitl.stack, uvloop\n"
            "args = build_parser('fly').parse_args(['fly', 'paper-stabilization'])\n"
            "sim, ap = stack_args(args, plan_flight(args))\n"
            "assert sim[sim.index('--init-euler-deg') + 1] == '-28.0,13.0,-23.0', sim\n"
            "assert ap[:2] == ['--kappa', '0.075'], ap")
    assert _loaded_after(code, (*HEAVY, "pymavlink", "mavlink_dialect.links",
                                "mavlink_dialect.fastcodec", "gcs.client")) == []


def test_one_command_builds_only_its_own_parser() -> None:
    from gcs.cli import COMMANDS, build_parser

    parser = build_parser("fly")
    sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices)
    assert list(sub.choices) == ["fly"]
    full = next(a for a in build_parser()._actions if hasattr(a, "choices") and a.choices)
    assert tuple(full.choices) == COMMANDS  # every command, in the order --help lists them


def test_fly_parses_the_same_alone_and_in_the_full_parser() -> None:
    from gcs.cli import build_parser

    argv = ["fly", "paper-disturbance", "--seed", "3", "--no-noise", "--kappa", "0.05",
            "--signing-key", "k.key", "--realtime", "--speed", "2", "--tlog", "x.tlog"]
    alone, full = build_parser("fly").parse_args(argv), build_parser().parse_args(argv)
    assert {k: v for k, v in vars(alone).items() if k != "func"} == \
        {k: v for k, v in vars(full).items() if k != "func"}
    # the --signing-key of gcs fly is the link tools' option, word for word
    from gcs.connection import add_link_options

    def signing(parser: object) -> tuple[str | None, str | None]:
        action = next(a for a in parser._actions if "--signing-key" in a.option_strings)
        return action.help, action.metavar

    fly = build_parser("fly")
    fly_p = next(a for a in fly._actions if hasattr(a, "choices") and a.choices).choices["fly"]
    import argparse

    links = argparse.ArgumentParser()
    add_link_options(links)
    assert signing(fly_p) == signing(links)
