"""``sitl fleet --count N``: N vehicles (one simulator, N autopilots) on one Zenoh network.

Vehicle ``i`` (system id ``first + i``, ids 1..N by default, seed ``--seed + i``) is one of
the N vehicles of a single ``sitl serve --vehicles N`` (:mod:`sitl.fleet_server`: each on a
free TCP port of its own, served as by a separate simulator) and an ``autopilot --zenoh``
connected to it: N + 1 processes (``--sim-per-vehicle``: one ``sitl serve`` per vehicle,
2 N processes, as before; the same flights).  Every autopilot is on the same
Zenoh network (``--zenoh-connect``, default ``tcp/127.0.0.1:7447``) under the same key
prefix (``--prefix``, default ``fleet``).  UDP: each autopilot binds free local ports; it
sends to no UDP ground station unless ``--gcs-base-port B`` (vehicle ``i`` to ``B + i``, as
PX4's multi-vehicle SITL does for its API ports) or ``--api-base-port A``; its UDP links
still answer whoever talks to them.  ``--router`` also starts ``gcs router`` listening on
the connect endpoints (or the default one), first.  ``--signing-key FILE``: every vehicle
signs and checks with the fleet's key (MAVLink 2 signing on all its links, Zenoh too), from
a key file of its own beside FILE (``fleet.key``: ``fleet-sys3.key``), made with FILE's key
the first time and kept after, as each PX4 vehicle keeps the key it was given in its own
storage (a SETUP_SIGNING to one vehicle lasts; a start says which keys differ from FILE's):
its own timestamp, never reused.

Processes (:mod:`sitl.processes`): every child is started with ``PR_SET_PDEATHSIG`` =
SIGTERM (Linux), so that it is stopped even if this process is killed with SIGKILL:
children are never orphaned.
SIGINT, SIGTERM or SIGHUP stops the autopilots, then the simulator(s), then the router (SIGTERM,
then SIGKILL after 5 s each), and exits 0; a child that exits on its own stops the whole
fleet with exit code 1 (its last output lines are printed).

Output: one line per vehicle, then ``fleet: N vehicles running ...`` once all are up.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavlink_dialect.cliargs import int_arg, port_arg, seed_arg
from mavlink_dialect.signing import KeyFile, SigningError
from mavlink_dialect.zenoh.options import (
    DEFAULT_ROUTER_ENDPOINT,
    ZenohOptions,
    add_zenoh_options,
    options_from_args,
    zenoh_child_args,
)
from sitl.processes import STOP_SIGNALS, Child, ChildError, spawn

START_TIMEOUT_S = 60.0
#: The fleet simulator's --spin-ms: the last millisecond of each period in a precise
#: blocking sleep (sitl.fleet_server), since the event loop's timers are up to 1 ms late.
FLEET_SLEEP_MS = 1


class FleetError(RuntimeError):
    """A child did not start, or exited on its own (exit code 1)."""


@dataclass
class FleetConfig:
    """What ``sitl fleet`` starts."""

    count: int
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    prefix: str = "fleet"
    first_system_id: int = 1
    lockstep: bool = False
    router: bool = False
    gcs_base_port: int | None = None
    api_base_port: int | None = None
    log_dir: str | None = None
    seed: int = 0
    host: str = "127.0.0.1"
    sim_args: Sequence[str] = ()
    autopilot_args: Sequence[str] = ()
    sim_per_vehicle: bool = False
    """One ``sitl serve`` per vehicle instead of one ``sitl serve --vehicles N``."""
    signing_key: Path | None = None
    """The fleet's signing key file (``--signing-key``); None: no signing."""

    def system_ids(self) -> range:
        """The vehicles' system ids."""
        return range(self.first_system_id, self.first_system_id + self.count)


@dataclass
class FleetMember:
    """One vehicle of the fleet: its simulator (shared by default) and autopilot children."""

    system_id: int
    sim: Child | None = None
    autopilot: Child | None = None
    sim_port: int = 0


class Fleet:
    """The children of a fleet: start them, watch them, stop them."""

    def __init__(self, config: FleetConfig, out: Any = None) -> None:
        self.config = config
        self.out = out if out is not None else sys.stdout
        self.router: Child | None = None
        self.vehicles: list[FleetMember] = [FleetMember(i) for i in config.system_ids()]

    def say(self, text: str, *, error: bool = False) -> None:
        """One line of output (an error on stderr)."""
        print(f"fleet: {text}", file=sys.stderr if error else self.out, flush=True)

    def children(self) -> list[Child]:
        """Every child started so far."""
        out = [c for v in self.vehicles for c in (v.autopilot, v.sim) if c is not None]
        out += [self.router] if self.router is not None else []
        return list({id(c): c for c in out}.values())  # the shared simulator once

    def router_endpoints(self) -> tuple[str, ...]:
        """Where the router of ``--router`` listens: the connect endpoints, or the default."""
        return self.config.zenoh.connect or (DEFAULT_ROUTER_ENDPOINT,)

    async def start(self) -> None:
        """Router, then every simulator, then every autopilot; raises :class:`FleetError`."""
        cfg = self.config
        keys: dict[int, Path] = {}
        if cfg.signing_key is not None:  # before any child: a bad file stops nothing
            keys, differ = vehicle_key_files(cfg.signing_key, cfg.system_ids())
            for line in differ:
                self.say(line)
        if cfg.router:
            listen = [a for ep in self.router_endpoints() for a in ("--listen", ep)]
            self.router = await spawn("router", ["-m", "gcs", "router", *listen],
                                      die_with_parent=True)
            await self._started(self.router, r"^router: listening")
            self.say(f"router listening on {','.join(self.router_endpoints())} "
                     f"(pid {self.router.process.pid})")
        lock = ["--lockstep"] if cfg.lockstep else []
        if not cfg.sim_per_vehicle:
            await self._start_fleet_sim(lock)

        async def start_sim(v: FleetMember) -> None:
            v.sim = await spawn(f"simulator {v.system_id}", [
                "-m", "sitl", "serve", "--host", cfg.host, "--port", "0", "--system-id",
                str(v.system_id), "--seed", str(cfg.seed + v.system_id - cfg.first_system_id),
                "--spin-ms", "0",  # N spinning simulators would take a CPU each
                *lock, *cfg.sim_args], die_with_parent=True)
            match = await self._started(v.sim, r"listening on tcp:([\d.]+):(\d+)")
            v.sim_port = int(match.group(2))

        if cfg.sim_per_vehicle:
            await _all(start_sim, self.vehicles)
        zenoh = ["--zenoh", "--zenoh-prefix", cfg.prefix, *zenoh_child_args(cfg.zenoh)]
        logging = ["--log-dir", cfg.log_dir] if cfg.log_dir is not None else ["--no-log"]

        async def start_autopilot(v: FleetMember) -> None:
            k = v.system_id - cfg.first_system_id
            udp = ["--gcs-local-port", "0", "--api-local-port", "0"]
            udp += ["--no-gcs-remote"] if cfg.gcs_base_port is None \
                else ["--gcs-port", str(cfg.gcs_base_port + k)]
            udp += ["--no-api-remote"] if cfg.api_base_port is None \
                else ["--api-port", str(cfg.api_base_port + k)]
            signing = ["--signing-key", str(keys[v.system_id])] if keys else []
            v.autopilot = await spawn(f"autopilot {v.system_id}", [
                "-m", "autopilot", "--sim", f"tcp:{cfg.host}:{v.sim_port}", "--host", cfg.host,
                "--system-id", str(v.system_id), *udp, *zenoh, *lock, *logging, *signing,
                *cfg.autopilot_args], die_with_parent=True)
            line = await self._started(v.autopilot, r"^autopilot: system.*")
            self.say(f"vehicle {v.system_id}: sim tcp:{cfg.host}:{v.sim_port} (pid "
                     f"{v.sim.process.pid if v.sim else '?'}), autopilot pid "
                     f"{v.autopilot.process.pid}: {line.group(0).removeprefix('autopilot: ')}")

        await _all(start_autopilot, self.vehicles)
        ids = self.config.system_ids()
        self.say(f"{cfg.count} vehicles running (system ids {ids[0]}..{ids[-1]}, zenoh "
                 f"{cfg.prefix}/* {cfg.zenoh.describe()}{', lockstep' if cfg.lockstep else ''})")

    async def _start_fleet_sim(self, lock: list[str]) -> None:
        """One ``sitl serve --vehicles N`` for the whole fleet; each vehicle's port read."""
        cfg = self.config
        sim = await spawn("simulator", [
            "-m", "sitl", "serve", "--vehicles", str(cfg.count), "--host", cfg.host,
            "--port", "0", "--system-id", str(cfg.first_system_id), "--seed", str(cfg.seed),
            "--spin-ms", str(FLEET_SLEEP_MS), *lock, *cfg.sim_args], die_with_parent=True)
        ports: dict[int, int] = {}
        try:
            while len(ports) < cfg.count:
                match = await sim.first_line(r"system (\d+) listening on tcp:([\d.]+):(\d+)",
                                             START_TIMEOUT_S)
                ports[int(match.group(1))] = int(match.group(3))
        except ChildError as exc:
            raise FleetError(str(exc)) from None
        finally:
            for v in self.vehicles:
                v.sim = sim  # stopped with the fleet even if it did not start
        sim.start_draining()
        for v in self.vehicles:
            v.sim_port = ports[v.system_id]

    async def _started(self, child: Child, pattern: str) -> Any:
        try:
            match = await child.first_line(pattern, START_TIMEOUT_S)
        except ChildError as exc:
            raise FleetError(str(exc)) from None
        child.start_draining()
        return match

    async def watch(self) -> Child:
        """Until a child exits; returns it."""
        waits = {asyncio.ensure_future(c.process.wait()): c for c in self.children()}
        try:
            done, _ = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for fut in waits:
                fut.cancel()
        return waits[next(iter(done))]

    async def stop(self) -> None:
        """Stop the autopilots, then the simulator(s), then the router (each group at once)."""
        sims = list({id(v.sim): v.sim for v in self.vehicles if v.sim is not None}.values())
        for group in ([v.autopilot for v in self.vehicles], sims, [self.router]):
            await asyncio.gather(*(c.stop() for c in group if c is not None))


def vehicle_key_file(path: Path, system_id: int) -> Path:
    """Vehicle ``system_id``'s key file beside the fleet's (``fleet.key``: ``fleet-sys3.key``)."""
    return path.with_name(f"{path.stem}-sys{system_id}{path.suffix}")


def vehicle_key_files(path: Path, system_ids: Sequence[int]) -> tuple[dict[int, Path], list[str]]:
    """Each vehicle's own key file, given the key of ``path`` when it has none yet.

    A vehicle keeps the key file it has, as a PX4 vehicle keeps the key it was given: a key
    set or removed by SETUP_SIGNING stays (the lines returned say which vehicles' keys
    differ from the fleet's); a new file gets the fleet's key and timestamp.  Returns the
    files by system id and those lines; FleetError for a file that cannot be read or written.
    """
    try:
        fleet = KeyFile.load(path, must_exist=True)
        files, differ = {}, []
        for sysid in system_ids:
            file = files[sysid] = vehicle_key_file(path, sysid)
            fresh = not file.exists()
            own = KeyFile.load(file)
            if fresh:
                own.set_key(fleet.key, fleet.timestamp)
            elif own.key != fleet.key:
                what = "no key (signing off)" if own.key is None else "a key of its own"
                differ.append(f"vehicle {sysid} keeps {what} in {file}, not {path}'s "
                              f"(delete that file to give it {path}'s)")
    except SigningError as exc:
        raise FleetError(str(exc)) from None
    except OSError as exc:
        raise FleetError(f"signing key {exc.filename}: {exc.strerror or exc}") from None
    return files, differ


async def _all(start: Callable[[FleetMember], Any], vehicles: Sequence[FleetMember]) -> None:
    """``start(v)`` for every vehicle at once; the first failure cancels the others."""
    try:
        async with asyncio.TaskGroup() as group:
            for v in vehicles:
                group.create_task(start(v))
    except ExceptionGroup as eg:
        raise eg.exceptions[0] from None


async def run_fleet(config: FleetConfig) -> int:
    """Start the fleet, run until SIGINT/SIGTERM/SIGHUP or a child's exit, stop it; exit code."""
    fleet = Fleet(config)
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in STOP_SIGNALS:
        loop.add_signal_handler(sig, stop.set)
    stopper = asyncio.ensure_future(stop.wait())
    code = 0
    try:
        starting = asyncio.ensure_future(fleet.start())
        await asyncio.wait([starting, stopper], return_when=asyncio.FIRST_COMPLETED)
        if not starting.done():  # a signal during the start
            starting.cancel()
            with contextlib.suppress(asyncio.CancelledError, FleetError, OSError):
                await starting
            fleet.say("interrupted while starting")
            return 0
        starting.result()  # FleetError
        watcher = asyncio.ensure_future(fleet.watch())
        await asyncio.wait([watcher, stopper], return_when=asyncio.FIRST_COMPLETED)
        if watcher.done():
            child = watcher.result()
            fleet.say(f"{child.name} exited with code {child.process.returncode}: "
                      f"{child.error_text()}; stopping the fleet", error=True)
            code = 1
        else:
            watcher.cancel()
    except (FleetError, OSError) as exc:
        fleet.say(f"error: {exc}", error=True)
        code = 1
    finally:
        stopper.cancel()
        await fleet.stop()
        for sig in STOP_SIGNALS:
            loop.remove_signal_handler(sig)
    fleet.say("stopped")
    return code


count_arg = int_arg("a number of vehicles", "must be 1..255", 1, 255)
"""Argparse type: a number of vehicles 1..255."""


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``fleet`` on the ``sitl`` subcommands."""
    p = sub.add_parser("fleet", help="run N vehicles (one simulator process, N autopilots) "
                       "on one Zenoh network")
    p.add_argument("--count", type=count_arg, default=1, metavar="N",
                   help="number of vehicles (default 1); system ids 1..N")
    p.add_argument("--first-system-id", type=count_arg, default=1, metavar="ID",
                   help="system id of the first vehicle (default 1)")
    add_zenoh_options(p)
    p.add_argument("--router", action="store_true",
                   help="also start a Zenoh router (gcs router) on the connect endpoints")
    p.add_argument("--lockstep", action="store_true",
                   help="each pair in lockstep (as fast as possible) instead of real time")
    p.add_argument("--gcs-base-port", type=port_arg, metavar="PORT",
                   help="vehicle i's GCS UDP link sends to PORT + i - 1 (default: no UDP "
                   "ground station; use gcs bridge)")
    p.add_argument("--api-base-port", type=port_arg, metavar="PORT",
                   help="vehicle i's API UDP link sends to PORT + i - 1 (default: none)")
    p.add_argument("--host", default="127.0.0.1", help="address of the TCP and UDP sockets")
    p.add_argument("--seed", type=seed_arg, default=0,
                   help="AHRS noise seed of the first vehicle (vehicle i: seed + i - 1)")
    p.add_argument("--log-dir", metavar="DIR", default="logs",
                   help="where each autopilot writes its .tlog (default ./logs)")
    p.add_argument("--no-log", action="store_true", help="no flight logs")
    p.add_argument("--sim-arg", action="append", default=[], metavar="ARG",
                   help="extra option for every simulator (repeatable), e.g. "
                   "--sim-arg=--no-noise")
    p.add_argument("--sim-per-vehicle", action="store_true",
                   help="one simulator process per vehicle (2 N processes) instead of one "
                   "sitl serve --vehicles N for the fleet (N + 1)")
    p.add_argument("--autopilot-arg", action="append", default=[], metavar="ARG",
                   help="extra option for every autopilot (repeatable), e.g. "
                   "--autopilot-arg=--zenoh-streams=onboard")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing: every vehicle signs with the key in FILE, copied "
                   "once to a file of its own beside it (fleet.key: fleet-sys3.key) and "
                   "kept there (SETUP_SIGNING changes one vehicle's)")
    p.set_defaults(func=cmd_fleet)
    return p


def config_from_args(args: argparse.Namespace) -> FleetConfig:
    """:class:`FleetConfig` of the options; raises ValueError on inconsistent ones."""
    if args.first_system_id + args.count - 1 > 255:
        last = args.first_system_id + args.count - 1
        raise ValueError(f"system ids {args.first_system_id}..{last} go past 255")
    for name in ("gcs_base_port", "api_base_port"):
        base = getattr(args, name)
        if base is not None and (base == 0 or base + args.count - 1 > 65535):
            raise ValueError(f"--{name.replace('_', '-')} {base}: ports {base}.."
                             f"{base + args.count - 1} are not all valid")
    options = options_from_args(args)
    options.config()  # ValueError now rather than in every child
    key = None if args.signing_key is None else Path(args.signing_key)
    if key is not None:
        KeyFile.load(key, must_exist=True)  # SigningError (a ValueError): one line, exit 2
    if any(a.split("=", 1)[0] == "--signing-key" for a in args.autopilot_arg):
        raise ValueError("give the fleet's key with --signing-key FILE (each vehicle then has "
                         "its own key file), not as --autopilot-arg")
    return FleetConfig(
        count=args.count, zenoh=options, prefix=args.zenoh_prefix,
        first_system_id=args.first_system_id, lockstep=args.lockstep, router=args.router,
        gcs_base_port=args.gcs_base_port, api_base_port=args.api_base_port,
        log_dir=None if args.no_log else args.log_dir, seed=args.seed, host=args.host,
        sim_args=list(args.sim_arg), autopilot_args=list(args.autopilot_arg),
        sim_per_vehicle=args.sim_per_vehicle, signing_key=key)


def cmd_fleet(args: argparse.Namespace) -> int:
    """``sitl fleet``: returns the exit code (2 on bad options)."""
    from mavlink_dialect.event_loop import run

    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"sitl fleet: error: {exc}", file=sys.stderr)
        return 2
    return run(run_fleet(config))
