"""Command line of the ground-station tools: ``python -m gcs COMMAND``."""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence

from autopilot.cliargs import CliParser, positive_float_arg
from autopilot.law import GainError
from gcs.client import GcsClient, LinkTimeout
from gcs.fly import FlightError, fly
from gcs.stack import Stack, StackError
from mavlink_dialect.links import parse_endpoint
from sitl.cli import add_run_options, gains_from_args, scenario_from_args, write_outputs
from sitl.metrics import summarize
from sitl.vehicle import VehicleError, load_vehicle


class UsageError(ValueError):
    """Options that do not go together."""


def _stack_args(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """Command-line options passed on to the simulator and the autopilot children."""
    sim: list[str] = ["--seed", str(args.seed)]
    scenario = scenario_from_args(args)
    sim += ["--init-euler-deg", ",".join(repr(v) for v in scenario.init_euler_deg),
            "--init-rates-deg-s", ",".join(repr(v) for v in scenario.init_rates_deg_s)]
    if scenario.rate_range_deg_s is not None:
        sim += ["--rate-range-deg-s", ",".join(repr(v) for v in scenario.rate_range_deg_s)]
    if args.no_noise:
        sim.append("--no-noise")
    if args.realtime and args.speed != 1.0:
        sim += ["--speed", repr(args.speed)]
    ap: list[str] = []
    gains = gains_from_args(args)
    ap += ["--kappa", repr(gains.kappa), "--rho", ",".join(map(repr, gains.rho_rad_s)),
           "--gamma-max", ",".join(map(repr, gains.gamma_max_nm))]
    if args.vehicle:
        sim += ["--vehicle", args.vehicle]
        ap += ["--vehicle", args.vehicle]
    return sim, ap


async def _fly(args: argparse.Namespace) -> int:
    if args.model != "quadrotor":
        raise UsageError("gcs fly flies the quadrotor model only (the simulator process)")
    if args.law != "bounded" or args.no_sign_selection:
        raise UsageError("gcs fly runs the autopilot's law, eq. (26)/(28): no --law or "
                         "--no-sign-selection")
    vehicle = load_vehicle(args.vehicle)
    gains = gains_from_args(args)
    scenario = scenario_from_args(args)
    lockstep = not args.realtime
    if args.connect:
        _, local = parse_endpoint(args.connect)
        client = await GcsClient(local).open()
        stack = None
    else:
        client = await GcsClient(("127.0.0.1", 0)).open()
        sim_args, ap_args = _stack_args(args)
        stack = Stack(gcs_port=client.local[1], lockstep=lockstep, sim_args=sim_args,
                      autopilot_args=ap_args)
    try:
        if stack is not None:
            await stack.start()
        traj = await fly(client, scenario, vehicle, gains, seed=args.seed,
                         noise=not args.no_noise, lockstep=lockstep)
    finally:
        client.close()
        if stack is not None:
            await stack.stop()
    summary = summarize(traj)
    summary.pop("max_abs_applied_torque_nm", None)  # not in the telemetry
    summary["transport"] = "mavlink"
    summary["lockstep"] = lockstep
    write_outputs(summary, traj, args)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m gcs``."""
    parser = CliParser(prog="gcs", description="Ground-station tools for the bounded autopilot.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=CliParser)
    fly_p = sub.add_parser("fly", help="fly a built-in scenario over MAVLink")
    add_run_options(fly_p)
    mode = fly_p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", default=True,
                      help="simulator and autopilot in lockstep, as fast as possible (default)")
    mode.add_argument("--realtime", action="store_true", help="paced by the wall clock")
    fly_p.add_argument("--speed", type=positive_float_arg, default=1.0,
                       help="real-time speed factor (with --realtime)")
    fly_p.add_argument("--connect", metavar="URL",
                       help="listen here for an already running stack (e.g. udp:127.0.0.1:14550)"
                       " instead of starting one")
    fly_p.set_defaults(func=_fly)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return asyncio.run(args.func(args))
    except KeyboardInterrupt:
        print(f"gcs {args.command}: interrupted", file=sys.stderr)
        return 130
    except (GainError, VehicleError, UsageError, ValueError) as exc:
        print(f"gcs {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (FlightError, StackError, LinkTimeout, OSError) as exc:
        print(f"gcs {args.command}: error: {exc}", file=sys.stderr)
        return 1
