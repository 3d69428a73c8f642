"""Command line of the ground-station tools: ``python -m gcs COMMAND``.

Each command lives in its own module: ``fly`` (:mod:`gcs.fly`), ``watch``, ``attitude`` and
``track`` (:mod:`gcs.setpoint_tools`), ``disturb``, ``param`` (:mod:`gcs.param_tool`),
``arm``, ``disarm`` and ``mode`` (:mod:`gcs.command_tools`), ``failure``
(:mod:`gcs.failure_tool`), ``signing``
(:mod:`gcs.signing_tool`), ``record`` (:mod:`gcs.record`,
with ``--zenoh`` :mod:`gcs.fleet_record`), ``bridge``, ``router``, ``replay`` and
``check-replay`` (:mod:`gcs.replay`), ``plot``, ``export`` (:mod:`gcs.export`).  Exit codes:
see :mod:`gcs.shell`.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Coroutine, Sequence
from typing import TYPE_CHECKING, Any

from mavlink_dialect.cliargs import (
    CliParser,
    UsageError,
    angle_deg_arg,
    describe_subcommands,
    finite_float_arg,
    floats_arg,
    nonnegative_float_arg,
    positive_float_arg,
)
from mavlink_dialect.constants import FORCE_ARM_DISARM_MAGIC

if TYPE_CHECKING:
    from gcs.fly_plan import FlyPlan

# Start-up (issue 15): this module imports only what building the parser needs, and
# ``gcs COMMAND`` builds only COMMAND's parser; each command's modules are imported when it
# runs (``gcs fly`` starts its simulator and autopilot before it imports numpy and the
# flight's modules, :func:`gcs.fly_plan.run_fly`).


def _stack_args(args: argparse.Namespace, plan: FlyPlan | None = None,
                vehicle_file: str | None = None) -> tuple[list[str], list[str]]:
    """Options of the simulator and autopilot children: :func:`gcs.fly_plan.stack_args`."""
    from gcs.fly_plan import stack_args

    return stack_args(args, plan, vehicle_file)


def _lazy(target: str) -> Callable[[argparse.Namespace], Coroutine[Any, Any, int]]:
    """The command ``module:function``, imported when run (matplotlib is slow to import)."""
    module_name, name = target.split(":")

    def command(args: argparse.Namespace) -> Coroutine[Any, Any, int]:
        return getattr(importlib.import_module(module_name), name)(args)

    return command


def unit_interval_arg(text: str) -> float:
    """Argparse type: a number in 0..1."""
    value = finite_float_arg(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in 0..1, got {text!r}")
    return value


def _add_setpoint_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--thrust", type=unit_interval_arg, metavar="0..1",
                   help="normalised collective thrust (default: not sent, the vehicle keeps "
                   "its own)")
    p.add_argument("--duration", type=positive_float_arg, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--rate-hz", type=positive_float_arg, default=20.0, metavar="HZ",
                   help="setpoint rate (default 20 Hz)")
    p.add_argument("--offboard", action="store_true",
                   help="switch to OFFBOARD (DO_SET_MODE) once streaming has started; when "
                   "the stream stops the vehicle falls back to STABILIZED after COM_OF_LOSS_T")


def _fly_command(args: argparse.Namespace) -> Coroutine[Any, Any, int]:
    """``gcs fly``, its children stopped on SIGTERM, SIGHUP and SIGINT.

    Called before the event loop runs.  With ``args.fork_start`` the children are forked
    from this process now (:func:`gcs.fly_plan.prepare_fly`; without it, or with
    ``BA_FORK_START=0``, spawned once the loop runs), the stop signals held meanwhile.
    """
    from gcs.fly_plan import prepare_fly, run_fly
    from sitl.processes import stop_on_signals

    if not args.fork_start:
        return stop_on_signals(run_fly(args))
    from sitl.forked import hold_stop_signals

    release = hold_stop_signals()  # until the loop stops the children on them
    try:
        start = prepare_fly(args, fork=True)
    except BaseException:
        release()
        raise

    async def fly() -> int:
        release()  # stop_on_signals handles them from here: one sent meanwhile lands now
        return await run_fly(args, start)

    return stop_on_signals(fly())


def add_signing_key_option(p: argparse.ArgumentParser) -> None:
    """``--signing-key FILE``, as :func:`gcs.connection.add_signing_option` adds it.

    Here so that ``gcs fly`` parses its options without importing the link code: it starts
    its children before it needs that.
    """
    p.add_argument("--signing-key", metavar="FILE",
                   help="sign every frame with the MAVLink 2 key in FILE and drop unsigned "
                   "ones (the vehicle's key: see gcs signing setup)")


def _add_fly(sub: Any) -> None:
    from sitl.cli import add_run_options

    fly_p = sub.add_parser("fly", help="fly a built-in scenario or a scenario file over "
                           "MAVLink, judging its [expect]")
    add_run_options(fly_p, files=True)
    mode = fly_p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", default=True,
                      help="simulator and autopilot in lockstep, as fast as possible (default)")
    mode.add_argument("--realtime", action="store_true", help="paced by the wall clock")
    fly_p.add_argument("--speed", type=positive_float_arg, metavar="X",
                       help="real-time speed factor (with --realtime only; default 1)")
    fly_p.add_argument("--connect", metavar="URL",
                       help="listen here for an already running stack (e.g. udp:127.0.0.1:14550,"
                       " or udpout:127.0.0.1:18570 beside another ground station) instead of "
                       "starting one; the simulator is first set up for the scenario "
                       "(MAV_CMD_BA_SIM_SETUP: seed, noise, test stand, rate-gyro range) and "
                       "the vehicle reset to its initial state (MAV_CMD_BA_SIM_RESET: "
                       "attitude, rates, --altitude-m), so flights repeat on one stack; "
                       "gains of the file or of --kappa/--rho/--gamma-max are set by "
                       "PARAM_SET (and stay), else it flies its own ATT_* gains; the summary "
                       "reports them and its clock as measured; a file's [vehicle] overrides "
                       "are refused (a running airframe cannot change)")
    fly_p.add_argument("--shm", action="store_true",
                       help="the simulator and the autopilot this command starts talk over "
                       "shared memory instead of TCP (the same frames, the same flight to the "
                       "bit; not with --connect)")
    fly_p.add_argument("--tlog", metavar="PATH",
                       help="write the autopilot's flight log (.tlog) here; with --connect, "
                       "the telemetry this ground station received")
    add_signing_key_option(fly_p)
    fly_p.set_defaults(func=_fly_command)


#: One example per subcommand (``gcs COMMAND --help``), the nested ones as "param set".
EXAMPLES = {
    "fly": "python -m gcs fly paper-stabilization --tlog flight.tlog --json summary.json",
    "watch": "python -m gcs watch --connect udp:127.0.0.1:14550 --once",
    "attitude": "python -m gcs attitude --roll 10 --pitch -5 --thrust 0.5 --offboard",
    "track": "python -m gcs track --axis roll --amplitude 20 --period 4 --offboard",
    "disturb": "python -m gcs disturb --torque 0.2,0,0 --duration 0.5",
    "param": "python -m gcs param set ATT_KAPPA 0.1",
    "param list": "python -m gcs param list",
    "param get": "python -m gcs param get ATT_KAPPA",
    "param set": "python -m gcs param set ATT_KAPPA 0.1",
    "arm": "python -m gcs arm",
    "disarm": "python -m gcs disarm --force",
    "mode": "python -m gcs mode offboard",
    "failure": "python -m gcs failure motor off -i 1",
    "record": "python -m gcs record flight.tlog --duration 60",
    "signing": "python -m gcs signing setup --key-file vehicle.key",
    "signing setup": "python -m gcs signing setup --key-file vehicle.key",
    "signing remove": "python -m gcs signing remove --signing-key vehicle.key",
    "bridge": "python -m gcs bridge --remote udp:127.0.0.1:14550",
    "router": "python -m gcs router --listen tcp/127.0.0.1:7447",
    "replay": "python -m gcs replay flight.tlog --to udp:127.0.0.1:14550 --speed 2",
    "check-replay": "python -m gcs check-replay flight.tlog",
    "plot": "python -m gcs plot flight.tlog -o flight.png",
    "export": "python -m gcs export flight.tlog --out flight-csv",
}


def _add_regress(sub: Any) -> None:
    """``gcs regress PATH...`` (:mod:`gcs.regress`), with its example."""
    from gcs import regress

    regress.add_parser(sub)
    EXAMPLES["regress"] = ("python -m gcs regress scenarios/ --jobs 2 --junit junit.xml "
                           "--report report/")


COMMANDS = ("fly", "regress", "watch", "attitude", "track", "disturb", "param", "arm",
            "disarm", "mode", "failure", "record", "signing", "bridge", "router", "replay",
            "check-replay", "plot", "export")
"""The subcommands, in the order ``gcs --help`` lists them."""


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Parser of ``python -m gcs``; with ``command`` (one of :data:`COMMANDS`) only its own.

    Each subcommand's options come from the module that runs it; building one parser
    imports only that subcommand's (``gcs fly`` no zenoh, ``gcs watch`` no scenario files).
    """
    parser = CliParser(prog="gcs", description="Ground-station tools for the bounded autopilot.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=CliParser)

    def want(name: str) -> bool:
        return command is None or command == name

    if want("fly"):
        _add_fly(sub)
    if want("regress"):
        _add_regress(sub)
    if command not in ("fly", "regress"):
        from gcs.connection import add_link_options
    if want("watch"):
        p = sub.add_parser("watch", help="live view of the vehicle (mode, attitude, torques, "
                           "motors, loop timing, messages)")
        add_link_options(p)
        p.add_argument("--duration", type=positive_float_arg, metavar="S",
                       help="stop after S seconds (default: until Ctrl-C)")
        p.add_argument("--once", action="store_true", help="print one snapshot and exit")
        p.set_defaults(func=_lazy("gcs.watch:cmd_watch"))
    if want("attitude") or want("track"):
        from gcs.setpoint_tools import AXES
    if want("attitude"):
        p = sub.add_parser("attitude", help="stream a constant attitude setpoint "
                           "(SET_ATTITUDE_TARGET)")
        add_link_options(p)
        for axis in AXES:  # ZYX Euler: pitch within +-90 deg, roll and yaw within +-180 deg
            p.add_argument(f"--{axis}", type=angle_deg_arg(90.0 if axis == "pitch" else 180.0),
                           default=0.0, metavar="DEG",
                           help=f"{axis} angle (deg, ZYX Euler, within "
                           f"+-{90 if axis == 'pitch' else 180}; default 0)")
        _add_setpoint_options(p)
        p.set_defaults(func=_lazy("gcs.setpoint_tools:cmd_attitude"))
    if want("track"):
        p = sub.add_parser("track", help="stream a sine or step reference on one axis")
        add_link_options(p)
        p.add_argument("--axis", choices=AXES, required=True,
                       help="the axis the reference moves on (ZYX Euler angle)")
        p.add_argument("--offset", type=finite_float_arg, default=0.0, metavar="DEG",
                       help="offset (deg, default 0)")
        p.add_argument("--amplitude", type=finite_float_arg, required=True, metavar="DEG",
                       help="amplitude (deg)")
        p.add_argument("--period", type=positive_float_arg, required=True, metavar="S",
                       help="period (s)")
        p.add_argument("--profile", choices=("sine", "step"), default="sine",
                       help="sine (default) or step (square wave)")
        _add_setpoint_options(p)
        p.set_defaults(func=_lazy("gcs.setpoint_tools:cmd_track"))
    if want("disturb"):
        p = sub.add_parser("disturb", help="inject a disturbance into the simulator")
        add_link_options(p)
        p.add_argument("--torque", type=floats_arg(3, "N m"), required=True, metavar="X,Y,Z",
                       help="torque (N m)")
        p.add_argument("--force", type=floats_arg(3, "N"), default=(0.0, 0.0, 0.0),
                       metavar="X,Y,Z", help="force at the centre of mass (N, default 0)")
        p.add_argument("--duration", type=positive_float_arg, required=True, metavar="S",
                       help="duration (s)")
        p.add_argument("--frame", choices=("body", "world"), default="body",
                       help="body (FRD, default) or world (NED)")
        p.add_argument("--at", type=nonnegative_float_arg, metavar="T",
                       help="start at simulated time T (s; default now)")
        p.add_argument("--after-release", type=nonnegative_float_arg, metavar="S",
                       help="start S seconds after the simulator's release (the first "
                       "period flown armed; BA_DISTURBANCE time_base RELEASE): sent before "
                       "arming, it acts from the release period on (0: in that period)")
        p.add_argument("--via", choices=("message", "command"), default="message",
                       help="BA_DISTURBANCE (default) or COMMAND_LONG MAV_CMD_BA_DISTURBANCE "
                       "(body frame, now, checked against its COMMAND_ACK)")
        p.set_defaults(func=_lazy("gcs.disturb:cmd_disturb"))
    if want("param"):
        p = sub.add_parser("param", help="list, read or set parameters")
        actions = p.add_subparsers(dest="action", required=True, parser_class=CliParser)
        a = actions.add_parser("list", help="every parameter (PARAM_REQUEST_LIST)")
        add_link_options(a)
        a = actions.add_parser("get", help="one parameter (PARAM_REQUEST_READ)")
        a.add_argument("name", metavar="NAME", help="parameter name, e.g. ATT_KAPPA")
        add_link_options(a)
        a = actions.add_parser("set", help="set one parameter (PARAM_SET) and check the echo")
        a.add_argument("name", metavar="NAME", help="parameter name, e.g. ATT_KAPPA")
        a.add_argument("value", metavar="VALUE",
                       help="new value (a number; checked against the parameter's range)")
        add_link_options(a)
        p.set_defaults(func=_lazy("gcs.param_tool:cmd_param"))
    if want("arm"):
        p = sub.add_parser("arm", help="arm (MAV_CMD_COMPONENT_ARM_DISARM)")
        add_link_options(p)
        p.set_defaults(func=_lazy("gcs.command_tools:cmd_arm"))
    if want("disarm"):
        p = sub.add_parser("disarm", help="disarm (MAV_CMD_COMPONENT_ARM_DISARM)")
        add_link_options(p)
        p.add_argument("--force", action="store_true",
                       help=f"force ({FORCE_ARM_DISARM_MAGIC:g}), as in the air")
        p.set_defaults(func=_lazy("gcs.command_tools:cmd_arm"))
    if want("mode"):
        from gcs.command_tools import mode_arg

        p = sub.add_parser("mode", help="change the flight mode (MAV_CMD_DO_SET_MODE)")
        p.add_argument("mode", type=mode_arg, metavar="NAME",
                       help="stabilized, offboard or hold")
        add_link_options(p)
        p.set_defaults(func=_lazy("gcs.command_tools:cmd_mode"))
    if want("failure"):
        from gcs import failure_tool

        failure_tool.add_parser(sub, add_link_options)  # PX4's failure COMPONENT TYPE -i N
    if want("record"):
        from gcs import fleet_record

        p = sub.add_parser("record", help="record everything received as a .tlog")
        p.add_argument("out", metavar="OUT.tlog", nargs="?",
                       help="the .tlog to write (not with --zenoh: see --out-dir)")
        add_link_options(p)
        p.add_argument("--duration", type=positive_float_arg, metavar="S",
                       help="stop after S seconds (default: until Ctrl-C)")
        fleet_record.add_options(p)  # record --zenoh --out-dir DIR: a Zenoh fleet
        p.set_defaults(func=_lazy("gcs.record:cmd_record"))
    if want("signing"):
        from gcs import signing_tool

        signing_tool.add_parser(sub, add_link_options)  # gcs signing setup|remove
    if want("bridge"):
        from gcs import bridge

        bridge.add_parser(sub)  # a Zenoh fleet as one MAVLink UDP link
    if want("router"):
        from gcs import router

        router.add_parser(sub)  # a Zenoh router
    if want("replay"):
        p = sub.add_parser("replay", help="send a log's frames to a UDP address again")
        p.add_argument("log", metavar="LOG.tlog", help="the .tlog to send again")
        p.add_argument("--to", default="udp:127.0.0.1:14550", metavar="URL",
                       help="destination (default udp:127.0.0.1:14550)")
        p.add_argument("--speed", type=positive_float_arg, default=1.0, metavar="X",
                       help="time scale: X times faster than recorded (default 1)")
        p.set_defaults(func=_lazy("gcs.replay:cmd_replay"))
    if want("check-replay"):
        p = sub.add_parser("check-replay", help="re-run the law on a flight log and compare")
        p.add_argument("log", metavar="LOG.tlog", help="an autopilot flight log (.tlog)")
        p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the paper's)")
        p.add_argument("--tolerance", type=nonnegative_float_arg, default=1e-6,
                       metavar="X", help="largest deviation accepted (default 1e-6)")
        p.set_defaults(func=_lazy("gcs.replay:cmd_check_replay"))
    if want("plot"):
        p = sub.add_parser("plot", help="paper-style figures of a flight log")
        p.add_argument("log", metavar="LOG.tlog", help="a flight log (.tlog)")
        p.add_argument("-o", "--output", required=True, metavar="OUT.png",
                       help="the PNG to write (with --per-panel: the stem of each panel's)")
        p.add_argument("--per-panel", action="store_true",
                       help="one PNG per panel: OUT-angles.png, OUT-rates.png, ...")
        p.set_defaults(func=_lazy("gcs.plot:cmd_plot"))
    if want("export"):
        p = sub.add_parser("export", help="a flight log as CSV files (pandas, PlotJuggler)")
        p.add_argument("log", metavar="LOG.tlog", help="a flight log (.tlog)")
        p.add_argument("--out", required=True, metavar="DIR",
                       help="directory of the CSV files (created; files in it are replaced)")
        p.set_defaults(func=_lazy("gcs.export:cmd_export"))
    describe_subcommands(sub, EXAMPLES)
    return parser


def _usage_errors() -> tuple[type[BaseException], ...]:
    """Options or files that do not go (exit code 2); imported when one is raised."""
    from airframe.vehicle import VehicleError
    from autopilot.law import GainError

    return (GainError, VehicleError, UsageError, ValueError)


def _run_errors() -> tuple[type[BaseException], ...]:
    """A command that could not be carried out (exit code 1)."""
    from gcs.client import LinkTimeout
    from gcs.flight_setup import FlightError
    from gcs.shell import ToolError
    from mavlink_dialect.tlog import TlogError
    from sitl.processes import ChildError

    return (FlightError, ChildError, LinkTimeout, ToolError, TlogError, OSError)


def _run(main: Coroutine[Any, Any, int]) -> int:
    """:func:`mavlink_dialect.event_loop.run` (light: no bindings, no codecs before the spawn)."""
    from mavlink_dialect.event_loop import run

    return run(main)


def main(argv: Sequence[str] | None = None, *, fork_start: bool = False) -> int:
    """Entry point; returns the exit code.

    ``fork_start``: ``gcs fly`` may fork its children from this process
    (:mod:`sitl.forked`); only ``python -m gcs`` asks for it, as a program that calls
    ``main`` has its own streams, import hooks and threads a child must not inherit.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    args = parser.parse_args(argv)
    args.fork_start = fork_start
    try:
        from sitl.processes import Stopped
    except KeyboardInterrupt:  # a Ctrl-C at the very start
        print(f"gcs {args.command}: interrupted", file=sys.stderr)
        return 130

    try:
        return _run(args.func(args))
    except KeyboardInterrupt:
        print(f"gcs {args.command}: interrupted", file=sys.stderr)
        return 130
    except Stopped as exc:  # SIGTERM, SIGHUP or SIGINT, after its children were stopped
        print(f"gcs {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except _usage_errors() as exc:
        print(f"gcs {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except _run_errors() as exc:
        print(f"gcs {args.command}: error: {exc}", file=sys.stderr)
        return 1
