"""What ``gcs fly SCENARIO|FILE`` flies: the scenario file and the command line, reconciled.

A built-in name flies its shipped file (:func:`sitl.scenario_files.resolve_scenario`).
The file gives the scenario, model, seed, noise, gains, vehicle overrides and ``[expect]``;
an option given on the command line wins, as in ``sitl simulate FILE``.  Over MAVLink:

- the law is the autopilot's, eq. (26)/(28): a file's other law (or ``--law``,
  ``--no-sign-selection``) is refused (exit 2, one line);
- the model: ``quadrotor``, or ``rigid-body`` served by ``sitl serve --model rigid-body``
  (a stack this command starts; with ``--connect`` the running stack's model is flown);
- gains: a stack started with them (``--kappa ...`` of the autopilot); with ``--connect``
  the file's or the command line's are set by PARAM_SET
  (:func:`gcs.flight_setup.set_vehicle_gains`), else the vehicle flies its own ``ATT_*``;
- vehicle overrides: both children started with the merged vehicle file
  (:func:`gcs.flight_setup.vehicle_file_for`); with ``--connect`` refused (the airframe of a
  running vehicle cannot change);
- ``[expect]`` is judged (:func:`sitl.expectations.judge`) unless an option changes the
  flight it was written for (:data:`UNJUDGED`).

:func:`run_fly` runs the command.  Its start is ordered for speed (issue 15): the plan and
the ground station's socket need no numpy.  ``gcs fly`` forks its children before its
event loop runs (:func:`prepare_fly`, :meth:`sitl.stack.Stack.fork`): the autopilot once
the bindings are imported, the simulator once numpy is, each importing the rest of its own
modules while this process imports the flight's; spawned instead (``BA_FORK_START=0``,
:func:`run_fly` alone), the children are started first and this process imports the
flight's modules (numpy, the trajectory, the metrics) while they import theirs.  At the
end the children are stopped while the summary is worked out.
"""

from __future__ import annotations

import argparse
import socket
import sys
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from airframe.vehicle import Vehicle
from autopilot.law import Gains
from mavlink_dialect.cliargs import UsageError
from sitl.cli import with_overrides
from sitl.expectations import Verdict, judge, passed
from sitl.plant import Model
from sitl.scenario_files import ScenarioFile, resolve_scenario, scenario_gains
from sitl.scenarios import Scenario

if TYPE_CHECKING:  # numpy: a plan is made (and the children started) before it is imported
    from gcs.client import GcsClient
    from sitl.simulation import Trajectory
    from sitl.stack import Stack

UNJUDGED = (("duration", "--duration"), ("init_euler_deg", "--init-euler-deg"),
            ("init_rates_deg_s", "--init-rates-deg-s"))
"""Options that change the flight, so that a file's ``[expect]`` is not judged (as
``sitl simulate``)."""
FLIGHT_MODULES = ("gcs.fly", "sitl.simulation", "sitl.metrics")
"""What the flight and its summary import (numpy among them)."""
SEED_LIMIT = 2**48
"""Seeds sent by MAV_CMD_BA_SIM_SETUP are below this (two 24-bit halves)."""


@dataclass(frozen=True, slots=True)
class FlyPlan:
    """One ``gcs fly`` flight, every choice made."""

    spec: ScenarioFile
    scenario: Scenario
    model: Model
    gains: Gains
    gains_given: bool
    """The file or the command line names gains (with ``--connect``: set by PARAM_SET)."""
    seed: int
    noise: bool
    vehicle: Vehicle
    unjudged: str | None
    """Why ``[expect]`` is not judged (an option changed the flight), else None."""


def plan_flight(args: argparse.Namespace) -> FlyPlan:
    """The flight ``args`` ask for; :class:`~mavlink_dialect.cliargs.UsageError` if it cannot be."""
    if args.law not in (None, "bounded") or args.no_sign_selection:
        raise UsageError("gcs fly runs the autopilot's law, eq. (26)/(28): no --law or "
                         "--no-sign-selection")
    spec = resolve_scenario(args.scenario)
    if (spec.law or "bounded") != "bounded":
        raise UsageError(f"{spec.path}: law: gcs fly flies the autopilot's bounded law "
                         f"(26)/(28); {spec.law!r} flies in process only (sitl simulate)")
    model = Model(args.model or spec.model or Model.QUADROTOR.value)
    scenario = with_overrides(spec.scenario, args)
    if scenario.test_stand and model is not Model.QUADROTOR:
        raise UsageError(f"{spec.path}: test_stand: locks the quadrotor's translation; the "
                         "rigid body has none (give one of test_stand, --model rigid-body)")
    if args.connect and spec.vehicle_overrides:
        raise UsageError(f"{spec.path}: vehicle: --connect flies a running vehicle, whose "
                         "airframe cannot change: fly it without --connect (a stack started "
                         "with the merged vehicle file)")
    seed = args.seed if args.seed is not None else (spec.seed or 0)
    if args.connect and not 0 <= seed < SEED_LIMIT:
        raise UsageError(f"--seed: with --connect a seed is sent in two 24-bit halves "
                         f"(MAV_CMD_BA_SIM_SETUP): 0 <= seed < 2**48, got {seed}")
    noise = not args.no_noise and (spec.noise if spec.noise is not None else True)
    gains = scenario_gains(spec.gains, args.kappa, args.rho, args.gamma_max)
    given = bool(spec.gains) or any(v is not None for v in (args.kappa, args.rho,
                                                            args.gamma_max))
    changed = [flag for name, flag in UNJUDGED if getattr(args, name, None) is not None]
    unjudged = f"{', '.join(changed)} changed the flight the file's [expect] was written " \
        "for" if changed and not spec.expect.is_empty else None
    return FlyPlan(spec, scenario, model, gains, given, seed, noise,
                   spec.vehicle(args.vehicle), unjudged)


def simulator_args(scenario: Scenario, *, seed: int, noise: bool = True) -> list[str]:
    """``sitl serve`` options that start the simulator in ``scenario``'s initial state."""
    args = ["--seed", str(seed), "--altitude-m", repr(scenario.altitude_m),
            "--init-euler-deg", ",".join(repr(v) for v in scenario.init_euler_deg),
            "--init-rates-deg-s", ",".join(repr(v) for v in scenario.init_rates_deg_s)]
    if scenario.rate_range_deg_s is not None:
        args += ["--rate-range-deg-s", ",".join(repr(v) for v in scenario.rate_range_deg_s)]
    if not noise:
        args.append("--no-noise")
    if scenario.test_stand:
        args.append("--test-stand")
    return args


def judge_flight(plan: FlyPlan, traj: Trajectory, summary: dict) -> list[Verdict]:
    """Judge ``[expect]`` into ``summary`` (``expectations``, ``passed``); the failures."""
    if plan.spec.expect.is_empty:
        return []
    if plan.unjudged is not None:
        summary["expectations_skipped"] = plan.unjudged
        return []
    verdicts = judge(traj, plan.spec.expect)
    summary["expectations"] = [v.as_dict() for v in verdicts]
    summary["passed"] = passed(verdicts)
    return [v for v in verdicts if not v.passed]


def stack_args(args: argparse.Namespace, plan: FlyPlan | None = None,
               vehicle_file: str | None = None) -> tuple[list[str], list[str]]:
    """Command-line options passed on to the simulator and the autopilot children.

    ``plan`` defaults to :func:`gcs.fly_plan.plan_flight` of ``args``; ``vehicle_file``
    (default ``--vehicle``) is given to both children.
    """
    plan = plan_flight(args) if plan is None else plan
    sim = simulator_args(plan.scenario, seed=plan.seed, noise=plan.noise)
    if plan.model is not Model.QUADROTOR:
        sim += ["--model", plan.model.value]
    if args.speed is not None and args.speed != 1.0:
        sim += ["--speed", repr(args.speed)]
    ap: list[str] = []
    gains = plan.gains
    ap += ["--kappa", repr(gains.kappa), "--rho", ",".join(map(repr, gains.rho_rad_s)),
           "--gamma-max", ",".join(map(repr, gains.gamma_max_nm))]
    vehicle_file = vehicle_file if vehicle_file is not None else args.vehicle
    if vehicle_file:
        sim += ["--vehicle", vehicle_file]
        ap += ["--vehicle", vehicle_file]
    return sim, ap


def _import_flight_modules() -> None:
    """What the flight and its summary import (numpy, the trajectory, the metrics).

    The cyclic garbage collector is off meanwhile (imports make little garbage, and its
    passes over what they make cost a few per cent of them), then what they made is frozen
    out of its view, as :func:`mavlink_dialect.event_loop.run` did for what came before.
    """
    import gc
    import importlib

    gc.disable()
    try:
        for name in FLIGHT_MODULES:
            importlib.import_module(name)
    finally:
        gc.freeze()
        gc.enable()


async def _start_stack(stack: Stack, spawned: Callable[[], Awaitable[None]]) -> None:
    """Start the children; as soon as both are spawned, ``await spawned()``, then wait.

    ``Stack.start`` sets ``stack.autopilot`` once it has spawned it, then waits for both
    start-up lines: what ``spawned`` does (the ground station's socket, its imports) runs
    while the children import theirs, on the other core, instead of before them.
    """
    import asyncio

    start = asyncio.ensure_future(stack.start())
    try:
        while stack.autopilot is None and not start.done():
            await asyncio.sleep(0.001)
        await spawned()
        await start
    except BaseException:
        start.cancel()
        await asyncio.gather(start, return_exceptions=True)
        raise


@dataclass
class FlyStart:
    """What :func:`prepare_fly` made before the event loop: the plan, folders, stack."""

    plan: FlyPlan
    log_dir: str | None
    vehicle_dir: str | None
    keys: Any
    stack: Stack | None
    port_holder: socket.socket | None
    gcs_port: int


def prepare_fly(args: argparse.Namespace, *, fork: bool = False) -> FlyStart:
    """``gcs fly`` up to its children: options checked, the plan, the stack made.

    ``fork``: called before any event loop: the children are forked now from this
    process, once it has imported what they and the flight need (:mod:`sitl.forked`;
    where that cannot be, or with ``BA_FORK_START=0``, they are spawned by ``run_fly``).
    """
    import tempfile

    if args.speed is not None and not args.realtime:
        raise UsageError("--speed needs --realtime (lockstep runs as fast as possible)")
    if args.shm and args.connect:
        raise UsageError("--shm is for the stack gcs fly starts: with --connect it flies a "
                         "running one")
    plan = plan_flight(args)
    keys = None
    if args.signing_key:  # read (or refused) before anything is started
        from gcs.connection import signing_keys

        keys = signing_keys(args)
    if args.connect:
        return FlyStart(plan, None, None, keys, None, None, 0)
    from sitl.stack import Stack

    vehicle_file = args.vehicle
    vehicle_dir = None
    if plan.spec.vehicle_overrides:  # both children fly the merged airframe
        from gcs.flight_setup import vehicle_file_for

        vehicle_dir = tempfile.mkdtemp(prefix="gcs-fly-vehicle-")
        vehicle_file = str(vehicle_file_for(plan.spec, args.vehicle, vehicle_dir))
    sim_args, ap_args = stack_args(args, plan, vehicle_file)
    if args.signing_key:  # the stack's autopilot signs with the same key
        ap_args += ["--signing-key", args.signing_key]
    log_dir = tempfile.mkdtemp(prefix="gcs-fly-") if args.tlog else None
    # The ground station's port, held until its link binds it (after the spawn): the
    # autopilot greets it at its first step, once the simulator listens, well after.
    port_holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    port_holder.bind(("127.0.0.1", 0))
    gcs_port = port_holder.getsockname()[1]
    stack = Stack(gcs_port=gcs_port, lockstep=not args.realtime, sim_args=sim_args,
                  autopilot_args=ap_args, log_dir=log_dir,
                  transport="shm" if args.shm else "tcp")
    if fork:
        from sitl import forked

        try:
            if stack.fork(close_in_child=(port_holder.fileno(),)):  # the station's own
                forked.prepare(("gcs.client", *FLIGHT_MODULES))  # while the sim imports
        except BaseException:  # nothing else would stop the children or remove the dirs
            import shutil

            stack.abandon_forked()
            port_holder.close()
            for folder in (log_dir, vehicle_dir):
                if folder is not None:
                    shutil.rmtree(folder, ignore_errors=True)
            raise
    return FlyStart(plan, log_dir, vehicle_dir, keys, stack, port_holder, gcs_port)


async def run_fly(args: argparse.Namespace, start: FlyStart | None = None) -> int:
    """``gcs fly``: plan, start a stack (or join one, ``--connect``), fly, judge, write.

    ``start``: what :func:`prepare_fly` made before the loop (None: made here).
    """
    import asyncio
    import dataclasses
    import shutil
    import time
    from pathlib import Path

    start = prepare_fly(args) if start is None else start
    plan, keys, stack, log_dir = start.plan, start.keys, start.stack, start.log_dir
    vehicle_dir, port_holder, gcs_port = start.vehicle_dir, start.port_holder, start.gcs_port
    vehicle, gains, scenario = plan.vehicle, plan.gains, plan.scenario
    lockstep = not args.realtime
    recorder = None
    stopping: asyncio.Future[None] | None = None
    client: GcsClient | None = None
    if args.connect:
        from gcs.connection import VehicleClient, connect_endpoint

        local, remote = connect_endpoint(args.connect)
        client = await VehicleClient(local, signing=keys, remote=remote).open()
        if args.tlog:  # no access to the autopilot's log: keep what this station receives
            from mavlink_dialect.tlog import TlogWriter

            recorder = TlogWriter(args.tlog)
            client.subscribe("*", lambda m: recorder.write(time.time_ns() // 1000,
                                                           m.get_msgbuf()))
    try:
        if stack is not None:
            assert port_holder is not None

            async def spawned() -> None:
                nonlocal client
                from gcs.client import GcsClient

                # the link takes the held socket: no window for another process to bind it
                client = await GcsClient(("127.0.0.1", gcs_port), signing=keys).open(port_holder)
                _import_flight_modules()

            try:
                await _start_stack(stack, spawned)
            finally:
                if client is None:  # not handed over
                    port_holder.close()
        assert client is not None  # a stack's: opened once its children were spawned
        from gcs.client import LinkTimeout
        from gcs.fly import (
            LOCKSTEP_MIN_RATE,
            LOCKSTEP_OFFBOARD_TIMEOUT_S,
            START_TIMEOUT_S,
            fly,
            set_vehicle_gains,
            vehicle_gains,
        )
        from sitl.metrics import summarize

        if stack is None:  # the summary gives the gains the vehicle flies, not our defaults
            from gcs.shell import ToolError

            try:
                await client.wait_heartbeat(START_TIMEOUT_S)
            except LinkTimeout as exc:
                raise ToolError(str(exc)) from None
            if plan.gains_given:
                await set_vehicle_gains(client, gains)
            gains = await vehicle_gains(client)
        traj = await fly(client, scenario, vehicle, gains, seed=plan.seed,
                         noise=plan.noise, lockstep=lockstep,
                         offboard_timeout_s=LOCKSTEP_OFFBOARD_TIMEOUT_S
                         if (lockstep and stack is not None) else None,
                         setup=stack is None)
        if stack is not None:  # the children stop while the summary is worked out
            stopping = asyncio.ensure_future(stack.stop())
            await asyncio.sleep(0)  # the autopilot's SIGTERM is sent
        if plan.model is not Model.QUADROTOR:  # the telemetry does not say which model flew
            traj = dataclasses.replace(traj, model=plan.model)
        summary = summarize(traj)
        summary["transport"] = "mavlink"
        summary["lockstep"] = lockstep
        if stack is None:  # not our stack: its clock as measured
            summary["lockstep"] = summary["real_time_factor"] >= LOCKSTEP_MIN_RATE
            summary["clock"] = (f"measured: {summary['real_time_factor']:.1f}x real time "
                                f"(lockstep when >= {LOCKSTEP_MIN_RATE:g}x)")
        failed = judge_flight(plan, traj, summary)
    finally:
        if client is not None:
            client.close()
        if recorder is not None:
            recorder.close()
        if stack is not None:
            await (stopping if stopping is not None else stack.stop())
        if vehicle_dir is not None:
            shutil.rmtree(vehicle_dir, ignore_errors=True)
        if log_dir is not None:
            logs = sorted(Path(log_dir).glob("*.tlog"))
            if logs and stack is not None:
                Path(args.tlog).parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(logs[-1]), args.tlog)
            shutil.rmtree(log_dir, ignore_errors=True)
    from sitl.cli import write_outputs

    write_outputs(summary, traj, args)
    for verdict in failed:
        print(f"gcs fly: expectation failed: {verdict.text}", file=sys.stderr)
    return 1 if failed else 0
