"""Command line of the simulator: ``python -m sitl simulate SCENARIO [options]``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from autopilot.law import GainError, Gains, make_law
from sitl.metrics import summarize
from sitl.scenarios import SCENARIOS, Scenario
from sitl.simulation import Model, Trajectory, simulate
from sitl.vehicle import VehicleError, load_vehicle


class UsageError(Exception):
    """A bad command-line option; printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors in one line and exits with code 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message`` and exit 2."""
        self.exit(2, f"{self.prog}: error: {message}\n")


def floats(count: int, unit: str) -> Callable[[str], tuple[float, ...]]:
    """Argparse type for ``count`` comma-separated finite numbers."""

    def parse(text: str) -> tuple[float, ...]:
        parts = text.split(",")
        try:
            values = tuple(float(p) for p in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {count} comma-separated numbers ({unit}), got {text!r}") from None
        if len(values) != count or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(
                f"expected {count} comma-separated finite numbers ({unit}), got {text!r}")
        return values

    parse.__name__ = f"{count} numbers"
    return parse


def finite_float(text: str) -> float:
    """Argparse type for one finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def positive_float(text: str) -> float:
    """Argparse type for a finite number > 0."""
    value = finite_float(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def add_run_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every way of flying a scenario (here and in ``gcs fly``)."""
    p.add_argument("scenario", choices=sorted(SCENARIOS), help="built-in scenario")
    p.add_argument("--model", choices=[m.value for m in Model], default=Model.QUADROTOR.value,
                   help="dynamics closing the loop (default quadrotor)")
    p.add_argument("--law", choices=["bounded", "unbounded"], default="bounded",
                   help="bounded law (26)/(28) (default) or unbounded comparison law (31)")
    p.add_argument("--no-sign-selection", action="store_true",
                   help="use eq. (11) as printed instead of the sign-selecting (26)")
    p.add_argument("--init-euler-deg", type=floats(3, "deg"), metavar="R,P,Y",
                   help="initial roll, pitch, yaw (deg)")
    p.add_argument("--init-rates-deg-s", type=floats(3, "deg/s"), metavar="P,Q,R",
                   help="initial body rates (deg/s)")
    p.add_argument("--duration", type=positive_float, metavar="S", help="simulated seconds")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--no-noise", action="store_true", help="AHRS without noise or bias")
    p.add_argument("--kappa", type=finite_float, help="kappa (N m), Theorem 1")
    p.add_argument("--rho", type=floats(3, "rad/s"), metavar="X,Y,Z",
                   help="rho_i (rad/s) = slew-rate limits (Corollary 1)")
    p.add_argument("--gamma-max", type=floats(3, "N m"), metavar="X,Y,Z",
                   help="torque bounds (N m), eq. (10)")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the paper's)")
    p.add_argument("--json", metavar="PATH", default="-",
                   help="where to write the JSON summary ('-' stdout, the default)")
    p.add_argument("--plot", metavar="PATH.png", help="write angles, rates, torques to a PNG")


def gains_from_args(args: argparse.Namespace) -> Gains:
    """Paper gains with the command-line overrides; raises GainError on Theorem 1."""
    paper = Gains.paper()
    return Gains(
        kappa=paper.kappa if args.kappa is None else args.kappa,
        rho_rad_s=paper.rho_rad_s if args.rho is None else args.rho,
        gamma_max_nm=paper.gamma_max_nm if args.gamma_max is None else args.gamma_max,
    )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The named scenario with the initial-state and duration overrides."""
    scenario = SCENARIOS[args.scenario]
    changes: dict[str, object] = {}
    if args.init_euler_deg is not None:
        changes["init_euler_deg"] = args.init_euler_deg
    if args.init_rates_deg_s is not None:
        changes["init_rates_deg_s"] = args.init_rates_deg_s
    if args.duration is not None:
        changes["duration_s"] = args.duration
    return scenario.replace(**changes) if changes else scenario


def write_outputs(summary: dict, traj: Trajectory | None, args: argparse.Namespace) -> None:
    """Write the JSON summary (and the plot) where the options say."""
    text = json.dumps(summary, indent=2)
    if args.json == "-":
        print(text)
    else:
        with open(args.json, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
    if args.plot and traj is not None:
        from sitl.figures import plot_trajectory

        plot_trajectory(traj, args.plot)


def run_simulate(args: argparse.Namespace) -> int:
    """``sitl simulate``: fly a scenario in process."""
    gains = gains_from_args(args)
    vehicle = load_vehicle(args.vehicle)
    law = make_law(args.law, gains, sign_selection=not args.no_sign_selection)
    traj = simulate(scenario_from_args(args), law, vehicle, model=Model(args.model),
                    seed=args.seed, noise=not args.no_noise)
    write_outputs(summarize(traj), traj, args)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m sitl``."""
    parser = _Parser(prog="sitl", description="Quadrotor simulator for the bounded attitude law.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sim = sub.add_parser("simulate", help="fly a built-in scenario in process, print JSON")
    add_run_options(sim)
    sim.set_defaults(func=run_simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (GainError, VehicleError, UsageError) as exc:
        print(f"sitl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sitl {args.command}: error: {exc}", file=sys.stderr)
        return 1
