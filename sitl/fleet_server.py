"""``sitl serve --vehicles N``: N simulated vehicles in one process, each as a ``sitl serve``.

Vehicle ``i`` (0..N-1) has system id ``--system-id + i``, seed ``--seed + i`` and listens on
TCP ``--port + i`` (PX4's multi-vehicle SITL: 4560 + i), or with ``--port 0`` on a free port
of its own; every other option is the same for all.  Each vehicle is a
:class:`~sitl.server.Server` over its own :class:`~sitl.sim_core.SimCore`: one autopilot
connection, refusals of a second one, lockstep, reset, setup, disturbances, the idle hold
and ``--duration`` exactly as a separate ``sitl serve`` with that seed and system id (its
frames are the same bytes).  One event loop, one SIGINT/SIGTERM handler that stops every
vehicle; the process exits once every vehicle has stopped (a signal, or each one's
``--duration``), with code 1 if one of them failed.

Real time: one timer for the fleet instead of one per vehicle.  Absolute deadlines
``start + (n + (i + 1) / N) T / speed`` from the first connection of any vehicle
(``time.monotonic()``): vehicle ``i`` at phase ``i / N`` of the period, so that the N
autopilots do not all wake at the same instant and queue for the CPUs (measured: in phase,
``--in-phase``, the worst vehicle's period p99 grows with N; bench/bench_fleet.py).  The
event loop sleeps until ``--spin-ms`` before a deadline (its timers are off by up to a
millisecond) and the rest is one blocking ``time.sleep`` (the kernel's sub-millisecond
timer) instead of the single server's spin: the same pacing without burning a CPU, and no
message is read meanwhile (as during a spin).  Each tick advances one period of the
vehicles of its phase that have had a connection (a vehicle's clock starts there, as a
separate server's starts at its first connection), with the late, burst and slip rule of
:mod:`sitl.server` counted per vehicle (re-anchored by whole periods, phases kept).  A
vehicle whose simulation raises is stopped alone.  The garbage collector runs right after a
slot's periods (:data:`~mavlink_dialect.event_loop.QUIET_GC`), not inside the next one's.

Output (stdout): one line per vehicle, ``sitl serve: system S listening on tcp:HOST:PORT``
(the single server's line with the system id: a parser of that line still reads the port),
and on stderr one ``sitl serve: system S stopped at ...`` line per vehicle.
"""

from __future__ import annotations

import asyncio
import signal
import sys
import time
from dataclasses import replace
from typing import TextIO

from airframe.vehicle import Vehicle
from mavlink_dialect.event_loop import QUIET_GC, run
from mavlink_dialect.links import TcpLink
from sitl.server import MAX_BURST, Server
from sitl.sim_core import ConfigError, ServeConfig, SimCore

#: Most vehicles in one process: one per MAVLink system id.
MAX_VEHICLES = 255


def vehicle_configs(config: ServeConfig, count: int) -> list[ServeConfig]:
    """Vehicle ``i``'s options: ``config`` with system id, seed and port (unless 0) ``+ i``.

    Raises :class:`~sitl.sim_core.ConfigError` when the ids or ports do not all exist.
    """
    if not 1 <= count <= MAX_VEHICLES:
        raise ConfigError(f"--vehicles must be 1..{MAX_VEHICLES}, got {count}")
    last_id = config.system_id + count - 1
    if last_id > 255:
        raise ConfigError(f"--vehicles {count} from --system-id {config.system_id}: system ids "
                          f"{config.system_id}..{last_id} go past 255")
    if config.port and config.port + count - 1 > 65535:
        raise ConfigError(f"--vehicles {count} from --port {config.port}: ports "
                          f"{config.port}..{config.port + count - 1} go past 65535")
    return [replace(config, system_id=config.system_id + i, seed=config.seed + i,
                    port=config.port + i if config.port else 0) for i in range(count)]


class FleetVehicle(Server):
    """A :class:`Server` whose stop, signals and real-time ticks belong to its fleet."""

    def __init__(self, core: SimCore, config: ServeConfig, first_connection: asyncio.Event,
                 *, log: TextIO = sys.stderr) -> None:
        super().__init__(core, config, log=log)
        self.stop = asyncio.Event()
        """Set to stop this vehicle (a signal, or its own ``--duration``)."""
        self._first_connection = first_connection

    def _serve(self, link: TcpLink) -> None:
        super()._serve(link)
        self._first_connection.set()

    @property
    def ticking(self) -> bool:
        """Real time: True once connected (its clock runs from then), until it stops."""
        return self.connections > 0 and not self.core.done and not self.stop.is_set()

    def tick(self) -> None:
        """Real time: advance one period with the command in force and send the sample."""
        self._step()


class FleetServer:
    """N :class:`FleetVehicle` in one event loop, with one stop and one real-time timer."""

    def __init__(self, vehicle: Vehicle, configs: list[ServeConfig], *, in_phase: bool = False,
                 log: TextIO = sys.stderr) -> None:
        self.configs = configs
        self.in_phase = in_phase
        """Real time: every vehicle stepped at the same instant (else each at its phase)."""
        self.log = log
        self.first_connection = asyncio.Event()
        self.vehicles = [FleetVehicle(SimCore(vehicle, c), c, self.first_connection, log=log)
                         for c in configs]
        self.wakeups = 0
        """Real time: wake-ups of the fleet's timer (one per phase and period when on time)."""

    def stop(self) -> None:
        """Stop every vehicle (SIGINT, SIGTERM)."""
        for v in self.vehicles:
            v.stop.set()

    async def run(self) -> int:
        """Listen for every vehicle, serve until all have stopped; returns the exit code."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.stop)
        runs = [asyncio.create_task(v.run(v.stop)) for v in self.vehicles]
        ticker = None if self.configs[0].lockstep else asyncio.create_task(self._timer())
        try:
            done, pending = await asyncio.wait(runs, return_when=asyncio.FIRST_EXCEPTION)
            failed = [t for t in done if t.exception() is not None]
            if pending:  # a vehicle could not listen: the others stop too
                self.stop()
                await asyncio.wait(pending)
            if failed:
                raise failed[0].exception()  # type: ignore[misc]
        finally:
            if ticker is not None:
                ticker.cancel()
                await asyncio.gather(ticker, return_exceptions=True)
        return max(v.exit_code for v in self.vehicles)

    async def _timer(self) -> None:
        """:meth:`_realtime`; a failure of the timer itself stops every vehicle (exit 1)."""
        try:
            await self._realtime()
        except Exception as exc:  # noqa: BLE001 - reported, then a clean shutdown
            print(f"sitl serve: the fleet's timer stopped: {exc!r}", file=self.log, flush=True)
            for v in self.vehicles:
                v.exit_code = 1
            self.stop()

    async def _realtime(self) -> None:
        """One absolute-deadline timer for the fleet, from the first connection.

        Vehicle ``i`` of N is stepped at ``start + (n + (i + 1) / N) T / speed`` (its own
        phase; ``in_phase``: every vehicle at ``start + (n + 1) T / speed``).
        """
        await self.first_connection.wait()
        QUIET_GC.start()
        try:
            await self._slots()
        finally:
            QUIET_GC.stop()

    async def _slots(self) -> None:
        """The loop of :meth:`_realtime`: a wake-up per slot, its due periods, a collection."""
        period = self.vehicles[0].core.plant.period_s / self.configs[0].speed
        spin = self.configs[0].spin_s
        slots = 1 if self.in_phase else len(self.vehicles)
        sub = period / slots
        spin = min(spin, sub / 2)  # the event loop gets a turn in every slot, whatever N
        start, m = time.monotonic(), 0  # m: slots run so far
        while any(not v.core.done and not v.stop.is_set() for v in self.vehicles):
            deadline = start + (m + 1) * sub
            # the event loop's timers wake up to a millisecond off (a turn at least) ...
            await asyncio.sleep(max(0.0, deadline - time.monotonic() - spin))
            left = deadline - time.monotonic()
            if left > 0.0:  # ... so the last part is a precise sleep, not a spin
                time.sleep(left)
            self.wakeups += 1
            due = max(1, int((time.monotonic() - start) / sub) - m)
            if due > MAX_BURST * slots:  # re-anchored by whole periods: phases kept
                skip = -(-(due - MAX_BURST * slots) // slots) * slots  # whole periods, up
                for v in self.vehicles:
                    if v.ticking:
                        v.slipped += skip // slots
                start += skip * sub
                due -= skip
            steps: dict[int, int] = {}  # vehicle index -> periods run on this wake-up
            for _ in range(due):
                for i in range(m % slots, len(self.vehicles), slots):
                    v = self.vehicles[i]
                    if v.ticking:
                        steps[i] = steps.get(i, 0) + 1
                        self._tick(v)
                m += 1
            for i, count in steps.items():  # late: more than its one period on a wake-up
                if count > 1:
                    self.vehicles[i].late_ticks += 1
            QUIET_GC.collect()  # the slot's samples are out: the next deadline is a slot away

    def _tick(self, v: FleetVehicle) -> None:
        """One period of ``v``; an exception stops ``v`` alone (exit code 1 at the end)."""
        try:
            v.tick()
        except Exception as exc:  # noqa: BLE001 - reported, then that vehicle stops
            print(f"sitl serve: system {v.config.system_id}: simulation stopped: {exc!r}",
                  file=self.log, flush=True)
            v.exit_code = 1
            v.stop.set()


def serve_fleet(configs: list[ServeConfig], vehicle: Vehicle, *, in_phase: bool = False) -> int:
    """Run the vehicles of ``configs`` until SIGINT, SIGTERM or every ``--duration``.

    ``configs`` from :func:`vehicle_configs`; returns the exit code; OSError when a port
    cannot be listened on.
    """
    fleet = FleetServer(vehicle, configs, in_phase=in_phase)
    try:
        return run(fleet.run())
    except KeyboardInterrupt:
        return 0
