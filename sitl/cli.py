"""Command line of the simulator: ``python -m sitl simulate SCENARIO [options]``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from airframe.vehicle import VehicleError, load_vehicle
from autopilot.gain_params import add_gain_options, paper_gains_with
from autopilot.law import GainError, Gains, make_law
from mavlink_dialect.cliargs import (
    CliParser,
    UsageError,
    describe_subcommands,
    finite_float_arg,
    floats_arg,
    nonnegative_float_arg,
    port_arg,
    positive_float_arg,
    seed_arg,
    system_id_arg,
)
from sitl.plant import Model
from sitl.scenarios import SCENARIOS, Scenario

if TYPE_CHECKING:  # the in-process loop and its metrics (numpy) are imported where run
    from sitl.simulation import Trajectory


def add_run_options(p: argparse.ArgumentParser, *, files: bool = False) -> None:
    """Options shared by every way of flying a scenario (here and in ``gcs fly``).

    With ``files`` the scenario may also be a scenario file (:mod:`sitl.scenario_files`),
    whose model, law and seed apply unless given here (their defaults are then None).
    """
    if files:
        p.add_argument("scenario", metavar="SCENARIO|FILE",
                       help=f"built-in scenario ({', '.join(sorted(SCENARIOS))}) or a "
                       "scenario file (.toml: docs/scenario_files.md); its [expect] is "
                       "judged: exit code 1 when an expectation fails")
    else:
        p.add_argument("scenario", choices=sorted(SCENARIOS), help="built-in scenario")
    p.add_argument("--model", choices=[m.value for m in Model],
                   default=None if files else Model.QUADROTOR.value,
                   help="dynamics closing the loop (default quadrotor)")
    p.add_argument("--law", choices=["bounded", "unbounded"],
                   default=None if files else "bounded",
                   help="bounded law (26)/(28) (default) or unbounded comparison law (31)")
    p.add_argument("--no-sign-selection", action="store_true",
                   help="use eq. (11) as printed instead of the sign-selecting (26)")
    p.add_argument("--init-euler-deg", type=floats_arg(3, "deg"), metavar="R,P,Y",
                   help="initial roll, pitch, yaw (deg)")
    p.add_argument("--init-rates-deg-s", type=floats_arg(3, "deg/s"), metavar="P,Q,R",
                   help="initial body rates (deg/s)")
    p.add_argument("--duration", type=positive_float_arg, metavar="S", help="simulated seconds")
    p.add_argument("--altitude-m", type=nonnegative_float_arg, metavar="A",
                   help="initial height above the ground (m; default: the scenario's)")
    p.add_argument("--seed", type=seed_arg, default=None if files else 0,
                   help="noise seed (default 0)")
    p.add_argument("--no-noise", action="store_true", help="AHRS without noise or bias")
    add_gain_options(p)
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the paper's)")
    p.add_argument("--json", metavar="PATH", default="-",
                   help="where to write the JSON summary ('-' stdout, the default)")
    p.add_argument("--plot", metavar="PATH.png", help="write angles, rates, torques to a PNG")


def gains_from_args(args: argparse.Namespace) -> Gains:
    """Paper gains with the command-line overrides; raises GainError on Theorem 1."""
    return paper_gains_with(args.kappa, args.rho, args.gamma_max)


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The named scenario with the initial-state and duration overrides."""
    return with_overrides(SCENARIOS[args.scenario], args)


def with_overrides(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """``scenario`` with the command line's initial state, duration and altitude, if given."""
    changes: dict[str, Any] = {}
    if args.init_euler_deg is not None:
        changes["init_euler_deg"] = args.init_euler_deg
    if args.init_rates_deg_s is not None:
        changes["init_rates_deg_s"] = args.init_rates_deg_s
    if args.duration is not None:
        changes["duration_s"] = args.duration
    if getattr(args, "altitude_m", None) is not None:
        changes["altitude_m"] = args.altitude_m
    return dataclasses.replace(scenario, **changes) if changes else scenario


def write_outputs(summary: dict, traj: Trajectory | None, args: argparse.Namespace) -> None:
    """Write the JSON summary (and the plot) where the options say."""
    text = json.dumps(summary, indent=2)
    if args.json == "-":
        print(text)
    else:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n", encoding="utf-8")
    if args.plot and traj is not None:
        from sitl.figures import plot_trajectory

        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot_trajectory(traj, args.plot)


def run_simulate(args: argparse.Namespace) -> int:
    """``sitl simulate``: fly a scenario (built-in or file) in process."""
    from sitl.scenario_files import looks_like_file

    if args.scenario not in SCENARIOS and not looks_like_file(args.scenario):
        raise UsageError(f"argument SCENARIO|FILE: invalid choice: {args.scenario!r} "
                         f"(choose from {', '.join(sorted(SCENARIOS))}, or give a "
                         "scenario file)")
    return run_simulate_file(args)


#: Options that change what is flown, so that a file's ``[expect]`` is not judged.
_UNJUDGED = (("duration", "--duration"), ("init_euler_deg", "--init-euler-deg"),
             ("init_rates_deg_s", "--init-rates-deg-s"), ("law", "--law"),
             ("no_sign_selection", "--no-sign-selection"))


def run_simulate_file(args: argparse.Namespace) -> int:
    """``sitl simulate FILE``: the file's scenario, model, law, seed, noise, gains, vehicle.

    A built-in name flies its shipped file.  An option given on the command line wins over
    the file.  The file's ``[expect]`` is judged (``expectations`` and ``passed`` in the
    summary; exit code 1 and one line on stderr when one fails) unless an option changes
    the scenario or the law (``_UNJUDGED``: ``expectations_skipped`` says which); the
    gains, seed, noise, model, vehicle and altitude options keep it judged, for iterating.
    """
    from sitl.expectations import judge, passed
    from sitl.metrics import summarize
    from sitl.scenario_files import ScenarioFileError, resolve_scenario, scenario_gains
    from sitl.simulation import simulate

    spec = resolve_scenario(args.scenario)
    scenario = with_overrides(spec.scenario, args)
    law_name = args.law or spec.law or "bounded"
    sign = not args.no_sign_selection and law_name != "no-sign-selection"
    gains = scenario_gains(spec.gains, args.kappa, args.rho, args.gamma_max)
    law = make_law("unbounded" if law_name == "unbounded" else "bounded", gains,
                   sign_selection=sign)
    model = Model(args.model or spec.model or Model.QUADROTOR.value)
    if scenario.test_stand and model is not Model.QUADROTOR:
        raise ScenarioFileError(f"{spec.path}: test_stand: locks the quadrotor's translation; "
                                "the rigid body has none (give one of test_stand, --model "
                                "rigid-body)")
    noise = not args.no_noise and (spec.noise if spec.noise is not None else True)
    seed = args.seed if args.seed is not None else (spec.seed or 0)
    traj = simulate(scenario, law, spec.vehicle(args.vehicle), model=model, seed=seed,
                    noise=noise)
    summary = summarize(traj)
    failed: list[str] = []
    if not spec.expect.is_empty:
        changed = [flag for name, flag in _UNJUDGED if getattr(args, name, None)]
        if changed:
            summary["expectations_skipped"] = (f"{', '.join(changed)} changed the flight the "
                                               "file's [expect] was written for")
        else:
            verdicts = judge(traj, spec.expect)
            summary["expectations"] = [v.as_dict() for v in verdicts]
            summary["passed"] = passed(verdicts)
            failed = [v.text for v in verdicts if not v.passed]
    write_outputs(summary, traj, args)
    if failed:
        print(f"sitl simulate: expectation failed: {'; '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def add_serve_options(p: argparse.ArgumentParser) -> None:
    """Options of ``sitl serve`` (see :mod:`sitl.server` and :mod:`sitl.sim_core`)."""
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=port_arg, default=4560,
                   help="TCP port to listen on (default 4560; 0 picks a free one)")
    p.add_argument("--lockstep", action="store_true",
                   help="wait for the autopilot's answer to each sample (as fast as possible)")
    p.add_argument("--shm", metavar="NAME",
                   help="serve over shared memory /dev/shm/NAME instead of TCP (the autopilot "
                   "runs with --sim shm:NAME; same frames, no system call per step)")
    p.add_argument("--speed", type=positive_float_arg, metavar="X",
                   help="real-time factor, real time only: refused with --lockstep (default 1)")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the paper's)")
    p.add_argument("--seed", type=seed_arg, default=0,
                   help="AHRS and barometer noise seed (default 0)")
    p.add_argument("--no-noise", action="store_true",
                   help="AHRS and barometer without noise, bias or drift")
    p.add_argument("--init-euler-deg", type=floats_arg(3, "deg"), metavar="R,P,Y",
                   default=(0.0, 0.0, 0.0), help="initial roll, pitch, yaw (deg, default 0)")
    p.add_argument("--init-rates-deg-s", type=floats_arg(3, "deg/s"), metavar="P,Q,R",
                   default=(0.0, 0.0, 0.0), help="initial body rates (deg/s, default 0)")
    p.add_argument("--altitude-m", type=finite_float_arg, default=10.0, metavar="A",
                   help="initial height above the ground (m, default 10)")
    p.add_argument("--model", choices=[m.value for m in Model], default=Model.QUADROTOR.value,
                   help="dynamics (default quadrotor); rigid-body: eqs. (5)-(6) driven by the "
                   "rotor torques of eq. (42) of the motor commands, no translation")
    p.add_argument("--test-stand", action="store_true",
                   help="the quadrotor on an attitude test rig: translation locked at the "
                   "start (or reset) position, it turns freely and never meets the ground")
    p.add_argument("--system-id", type=system_id_arg, default=1, metavar="1..255",
                   help="MAVLink system id of the simulator (default 1)")
    p.add_argument("--rate-range-deg-s", type=floats_arg(3, "deg/s"), metavar="X,Y,Z",
                   help="rate-gyro range replacing the vehicle's (deg/s)")
    p.add_argument("--no-hold", action="store_true",
                   help="do not hold the vehicle at its initial state until armed")
    p.add_argument("--duration", type=positive_float_arg, metavar="S",
                   help="stop after S simulated seconds (default: run until SIGINT/SIGTERM)")
    p.add_argument("--takeover", action="store_true",
                   help="a new autopilot connection replaces the current one (default: the "
                   "first autopilot keeps the simulator, a second is refused)")
    p.add_argument("--spin-ms", type=nonnegative_float_arg, default=2.0, metavar="MS",
                   help="real time: spin on the clock for the last MS of each period, for "
                   "sub-millisecond pacing (default 2; 0 saves about 15 %% of a CPU)")
    p.add_argument("--vehicles", type=int, metavar="N",
                   help="simulate N vehicles in this process (sitl/fleet_server.py): vehicle i "
                   "(0..N-1) on port PORT + i (--port 0: a free one each), system id "
                   "SYSTEM_ID + i, seed SEED + i, each served as by its own sitl serve; real "
                   "time: one timer, vehicle i at phase i/N of the period, the last --spin-ms "
                   "before each deadline a precise sleep")
    p.add_argument("--in-phase", action="store_true",
                   help="with --vehicles, real time: step every vehicle at the same instant "
                   "(one wake-up per period) instead of each at its own phase")


def run_serve(args: argparse.Namespace) -> int:
    """``sitl serve``: the simulator process, a MAVLink HIL peer over TCP."""
    from sitl.server import serve
    from sitl.sim_core import ConfigError, ServeConfig

    if args.lockstep and args.speed is not None:
        raise UsageError("--speed is for real time: in --lockstep the simulator runs as fast "
                         "as the autopilot answers")
    shm = None
    if args.shm is not None:
        from mavlink_dialect.shm_segment import shm_name

        try:
            shm = shm_name(args.shm)
        except ValueError as exc:
            raise UsageError(f"--shm: {exc}") from None
        if args.takeover:
            raise UsageError("--takeover is for TCP: over shared memory the rings have one "
                             "writer each; stop the current autopilot instead")
    try:
        config = ServeConfig(
            host=args.host, port=args.port, lockstep=args.lockstep,
            speed=1.0 if args.speed is None else args.speed,
            seed=args.seed, noise=not args.no_noise, init_euler_deg=args.init_euler_deg,
            init_rates_deg_s=args.init_rates_deg_s, altitude_m=args.altitude_m,
            system_id=args.system_id, rate_range_deg_s=args.rate_range_deg_s,
            hold=not args.no_hold, duration_s=args.duration, spin_s=args.spin_ms / 1000.0,
            takeover=args.takeover, model=Model(args.model), test_stand=args.test_stand)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    if args.in_phase and args.lockstep:
        raise UsageError("--in-phase is for real time: in lockstep each vehicle steps on its "
                         "own autopilot's answer")
    if args.vehicles is not None:
        return _serve_vehicles(config, args)
    if args.in_phase:
        raise UsageError("--in-phase is for --vehicles N: one vehicle has one phase")
    return serve(config, load_vehicle(args.vehicle), shm=shm)


def _serve_vehicles(config: Any, args: argparse.Namespace) -> int:
    """``sitl serve --vehicles N``: N vehicles in one process (:mod:`sitl.fleet_server`)."""
    from sitl.fleet_server import serve_fleet, vehicle_configs
    from sitl.sim_core import ConfigError

    if getattr(args, "shm", None):
        raise UsageError("--shm serves one vehicle: give one of --shm, --vehicles")
    try:
        configs = vehicle_configs(config, args.vehicles)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    return serve_fleet(configs, load_vehicle(args.vehicle), in_phase=args.in_phase)


#: One example per subcommand (``sitl COMMAND --help``).
EXAMPLES = {
    "simulate": "python -m sitl simulate paper-stabilization --plot stabilization.png",
    "serve": "python -m sitl serve --lockstep --port 4560",
    "fleet": "python -m sitl fleet --count 3 --router --lockstep",
    "montecarlo": "python -m sitl montecarlo --model rigid-body --cases 100000 --duration 10 "
    "--json mc.json --out mc/",
}


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m sitl``."""
    from sitl import fleet, montecarlo_cli  # not for add_run_options (gcs fly): asyncio, zenoh

    parser = CliParser(prog="sitl", description="Quadrotor simulator for the bounded attitude law.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=CliParser)
    sim = sub.add_parser("simulate", help="fly a built-in scenario in process, print JSON")
    add_run_options(sim, files=True)
    sim.set_defaults(func=run_simulate)
    srv = sub.add_parser("serve", help="run the simulator process: MAVLink HIL over TCP")
    add_serve_options(srv)
    srv.set_defaults(func=run_serve)
    fleet.add_parser(sub)  # N simulator and autopilot pairs on one Zenoh network
    montecarlo_cli.add_parser(sub)  # Theorem 1 and Remark 4 at scale
    describe_subcommands(sub, EXAMPLES)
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
