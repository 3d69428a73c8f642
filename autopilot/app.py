"""The autopilot process: the bounded law at the AHRS rate, between a simulator and GCSs.

Wiring only.  The vehicle's core (parameters, modes, state, law, timing) is
:class:`~autopilot.core.FlightCore`, its control step :mod:`autopilot.step`, its MAVLink
services :mod:`autopilot.services`, the telemetry :mod:`autopilot.telemetry_source`; the
simulator link is :mod:`autopilot.sim_session`, the ground-station links
:mod:`autopilot.ground_stations`, the log :mod:`autopilot.flight_log`.

- Simulator link (TCP client, PX4's port 4560): every ATTITUDE_QUATERNION (the AHRS
  sample) runs one control step and is answered by HIL_ACTUATOR_CONTROLS (motor commands
  0..1 in ``controls[0..3]``, the armed bit in ``mode``, ``flags`` bit 0 in lockstep,
  ``time_usec`` echoing the sample's simulated time).
- Ground-station links (UDP, as PX4: local 18570 to 14550 for GCSs with PX4's "normal"
  stream rates, local 14580 to 14540 for offboard APIs with the "onboard" rates), each
  answering whoever talks to it; several ground stations at once.
- Time: in lockstep the clock is the samples' time (:class:`~autopilot.clock.SampleClock`);
  otherwise the wall clock.  The same code runs in both.
- Watchdog: no AHRS sample for 3 periods is a fault: the motors are stopped (commands 0,
  the safe state of a multirotor that has lost its attitude) and a STATUSTEXT sent
  (CRITICAL "motors stopped" when armed; a WARNING when disarmed, where nothing stops: a
  stall of a busy host must not sound an alarm on the ground); the fault clears, with
  another STATUSTEXT, when samples return.  In lockstep the clock is the simulator's time,
  which cannot run ahead of the autopilot while samples come: it trips only when the
  simulator's ground truth goes on without AHRS samples (a failure injected,
  :mod:`autopilot.services.failure_injection`); the simulator then ignores the zero
  commands as stale, and its ESC timeout (0.5 s) stops the motors.
- Flight log (:mod:`autopilot.flight_log`, what ``gcs check-replay`` reads): every frame
  sent and received, and per step the ATTITUDE_TARGET and BA_CONTROLLER_STATUS.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from airframe.vehicle import Vehicle
from autopilot import telemetry as tm
from autopilot import telemetry_source
from autopilot.clock import Clock, SampleClock, WallClock
from autopilot.controller import ControlOutput
from autopilot.core import FlightCore
from autopilot.flight_log import FlightLog
from autopilot.ground_stations import GroundStations
from autopilot.law import Gains
from autopilot.params import ParamStore
from autopilot.params_file import Saver
from autopilot.services import Services
from autopilot.services.effects import Broadcast, Effect, Reply, SaveParams, Text, ToSim
from autopilot.sim_session import SimSession
from autopilot.state import ZERO4
from autopilot.streams import LinkKind, StreamTable
from mavlink_dialect import mavlink
from mavlink_dialect.links import Address, Link
from mavlink_dialect.signing import KeyFile, LinkSigning, link_signing
from mavlink_dialect.udp_link import UdpLink

log = logging.getLogger("autopilot")

WATCHDOG_PERIODS = 3
WATCHDOG_SLACK_S = 0.001
"""The watchdog looks this long after the last sample's timeout could have run out."""


def watchdog_wait_s(last_us: int | None, now_us: int, timeout_us: int, period_s: float,
                    tripped: bool) -> float:
    """How long the watchdog sleeps before it looks again (s).

    Until the last sample's timeout could have run out (plus :data:`WATCHDOG_SLACK_S`),
    not every period (a fleet's CPU: one wake-up less per period); one period with no
    sample yet or once tripped (zeros every period).  Never longer than the timeout itself:
    a clock reset to a new simulation's time leaves ``last_us`` far ahead of ``now_us``.
    """
    if last_us is None or tripped:
        return period_s
    until_s = (last_us + timeout_us - now_us) * 1e-6 + WATCHDOG_SLACK_S
    return min(max(period_s, until_s), timeout_us * 1e-6 + WATCHDOG_SLACK_S)
IDLE_HEARTBEAT_S = 1.0
_M = mavlink
_TARGET = _M.MAVLINK_MSG_ID_ATTITUDE_TARGET
_STATUS = _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS
_FAST = telemetry_source.FAST


@dataclass(slots=True)
class AutopilotConfig:
    """Everything the process is started with."""

    vehicle: Vehicle
    gains: Gains = field(default_factory=Gains.paper)
    system_id: int | None = 1
    """MAVLink system id; None: the ``MAV_SYS_ID`` parameter (of the params file), else 1."""
    component_id: int = 1
    sim: Address = ("127.0.0.1", 4560)
    sim_shm: str | None = None
    """``--sim shm:NAME``: the shared-memory segment of ``sitl serve --shm NAME`` (not TCP)."""
    lockstep: bool = False
    gcs_local: Address = ("127.0.0.1", 18570)
    gcs_remote: Address | None = ("127.0.0.1", 14550)
    api_local: Address = ("127.0.0.1", 14580)
    api_remote: Address | None = ("127.0.0.1", 14540)
    params_file: Path | None = None
    log_dir: Path | None = None
    extra_links: list[Callable[[Autopilot], Any]] = field(default_factory=list)
    """Factories of more ground-station links (e.g. Zenoh): called at start with the
    autopilot, each returns an awaitable giving ``(link, stream_table)``."""
    signing: KeyFile | None = None  # MAVLink 2 signing key file of every GCS link; None: off


class Autopilot:
    """The autopilot process: one instance per vehicle."""

    def __init__(self, config: AutopilotConfig) -> None:
        self.config = config
        vehicle = config.vehicle
        self.period_s = vehicle.control_period_s
        self.clock: Clock = SampleClock() if config.lockstep else WallClock()
        params = ParamStore.for_airframe(vehicle, gains=config.gains,
                                         system_id=config.system_id or 1)
        self.param_warnings = [] if config.params_file is None else params.load(config.params_file)
        if config.system_id is None:  # MAV_SYS_ID "takes effect at restart": here
            config.system_id = int(params.value("MAV_SYS_ID"))
        self.core = FlightCore(vehicle, params, self.clock, system_id=config.system_id,
                               component_id=config.component_id, lockstep=config.lockstep)
        self.services = Services(self.core, persistent_params=config.params_file is not None)
        self.services.signing.keys = config.signing
        self.flight_log = FlightLog(config.system_id, config.component_id, self.core.state)
        self.ground = GroundStations(self.flight_log, self.clock.now_us)
        self.params_saver = Saver(config.params_file, params.save, self.ground.statustext)
        self.sim = SimSession(self.core, config.sim, self.flight_log, self.ground,
                              self.control_step, shm=config.sim_shm)
        self._last_step_wall = time.monotonic()
        self._tasks: list[asyncio.Task[Any]] = []
        self._stopping = asyncio.Event()

    @property
    def gcs_links(self) -> list[Any]:
        """The ground-station links (UDP first, then any extra transport such as Zenoh)."""
        return [g.link for g in self.ground.links]

    @property
    def time_boot_ms(self) -> int:
        """Autopilot time in ms, as MAVLink's ``time_boot_ms`` (uint32)."""
        return self.core.time_boot_ms

    def build(self, msg_id: int) -> Any:
        """The current value of a telemetry message, or None if it cannot be sent now."""
        return telemetry_source.build(self.core, msg_id)

    def build_fast(self, msg_id: int) -> Any:
        """:meth:`build` for the streams: the hot messages as payloads packed once."""
        return telemetry_source.build(self.core, msg_id, fast=True)

    # ----------------------------------------------------------------- control step
    def control_step(self) -> ControlOutput:
        """Run the law on the latest sample, answer the simulator, send telemetry."""
        wall0 = time.perf_counter()
        core, st = self.core, self.core.state
        mode = core.mode
        out, text = core.step()
        now = core.now_us
        if text:
            self.ground.statustext(_M.MAV_SEVERITY_WARNING, text)
        if core.mode is not mode:  # a failsafe's change: CURRENT_MODE as on a request's
            self.ground.broadcast(self.build(_M.MAVLINK_MSG_ID_CURRENT_MODE))
        self.sim.send_actuators(st.commands, st.sample.sim_time_us)
        step: dict[int, Any] = {}
        if self.flight_log.active:
            # Logged every step (whatever the stream rates) for gcs check-replay.
            step = {_TARGET: tm.attitude_target(core.time_boot_ms, st.q_ref, st.thrust,
                                                _FAST[_TARGET]),
                    _STATUS: telemetry_source.controller_status(core, _FAST[_STATUS])}
            self.flight_log.write_message(now, step[_TARGET])
            self.flight_log.write_message(now, step[_STATUS])
        self.ground.send_streams(now, self.build_fast, step)
        self._last_step_wall = time.monotonic()
        st.load = (time.perf_counter() - wall0) / self.period_s
        return out

    async def _watchdog(self) -> None:
        timeout_us = int(WATCHDOG_PERIODS * self.period_s * 1e6)
        st = self.core.state
        while not self._stopping.is_set():
            await asyncio.sleep(watchdog_wait_s(st.sample.received_us, self.core.now_us,
                                                timeout_us, self.period_s,
                                                st.fault_watchdog))
            now = self.core.now_us
            last = st.sample.received_us
            if last is not None and now - last > timeout_us and not st.fault_watchdog:
                st.fault_watchdog = True
                self.core.timing.watchdog_trips += 1  # the stall's period counts as late
                if st.armed:
                    self.ground.statustext(_M.MAV_SEVERITY_CRITICAL,
                                           "AHRS: no sample for 3 periods: motors stopped")
                else:  # nothing stopped: no alarm on a ground station (busy host, C's item 9)
                    self.ground.statustext(_M.MAV_SEVERITY_WARNING,
                                           "AHRS: no sample for 3 periods (disarmed)")
            if st.fault_watchdog:
                st.commands = ZERO4
                self.sim.send_actuators(ZERO4, st.sample.sim_time_us)
                self.ground.send_streams(now, self.build_fast)  # HEARTBEAT (CRITICAL) goes on

    async def _idle(self) -> None:
        """While no sample drives the loop: heartbeat and streams on the wall clock."""
        while not self._stopping.is_set():
            await asyncio.sleep(IDLE_HEARTBEAT_S)
            self.params_saver.retry()
            if time.monotonic() - self._last_step_wall >= IDLE_HEARTBEAT_S:
                self.ground.broadcast(self.build(_M.MAVLINK_MSG_ID_HEARTBEAT))
                self.ground.broadcast(self.build(_M.MAVLINK_MSG_ID_SYS_STATUS))

    # ----------------------------------------------------------------- GCS side
    def greet(self, link: Link, address: Address) -> None:
        """A new peer (its first HEARTBEAT) gets ours at once, not at the next 1 Hz one."""
        self.ground.reply(self.build(_M.MAVLINK_MSG_ID_HEARTBEAT), link, address)

    def on_gcs_message(self, msg: Any, link: Link, address: Address | None) -> None:
        """Handle one message from a ground station: its service, then its effects."""
        if self.sim.gate.from_gcs(msg, link, address):  # BA_LOCKSTEP: the gate's answer
            return
        if not self.services.handles(msg.get_type()):
            return
        self.flight_log.write(self.core.now_us, msg.get_msgbuf())
        self.apply(self.services.handle(msg, self.ground.table(link)), link, address)

    def apply(self, effects: list[Effect], link: Link, address: Address | None) -> None:
        """Carry out a service's effects, in order."""
        for e in effects:
            if isinstance(e, Reply):
                self.ground.reply(e.msg, link, address)
            elif isinstance(e, Broadcast):
                self.ground.broadcast(e.msg)
            elif isinstance(e, Text):
                if e.to_sender:
                    self.ground.statustext(e.severity, e.text, link, address)
                else:
                    self.ground.statustext(e.severity, e.text)
            elif isinstance(e, ToSim):
                self.sim.send(e.msg)
            elif isinstance(e, SaveParams):
                self.params_saver.save()

    def next_link_signing(self) -> LinkSigning | None:
        """The signing of the next ground-station link (None without ``--signing-key``).

        Its link id is its place among the links: 0 the GCS UDP link, 1 the API one, then
        the extra links (Zenoh: 2), so that no two links share a signing stream.
        """
        return link_signing(self.config.signing, len(self.ground.links))

    # ----------------------------------------------------------------- lifecycle
    async def start(self) -> None:
        """Open the links and the log, and start the tasks."""
        cfg = self.config
        loop_us = round(self.period_s * 1e6)
        for name, kind, local, remote in (
                ("gcs", LinkKind.NORMAL, cfg.gcs_local, cfg.gcs_remote),
                ("api", LinkKind.ONBOARD, cfg.api_local, cfg.api_remote)):
            link = UdpLink(name, cfg.system_id, cfg.component_id, self.on_gcs_message,
                           local=local, remote=remote, signing=self.next_link_signing())
            link.on_new_peer = self.greet
            await link.open()
            self.ground.add(link, StreamTable(kind, loop_period_us=loop_us))
        for factory in cfg.extra_links:
            self.ground.add(*await factory(self))
        if cfg.log_dir is not None:
            self.flight_log.open(cfg.log_dir, self.core.now_us, report=self.ground.statustext,
                                 first=self.services.parameters.all_values())
        for text in self.param_warnings:
            log.warning("params: %s", text)
        self._tasks = [asyncio.create_task(self.sim.run(self._stopping), name="sim"),
                       asyncio.create_task(self._idle(), name="idle"),
                       asyncio.create_task(self._watchdog(), name="watchdog")]

    async def stop(self) -> None:
        """Stop the tasks, close the links and the log."""
        self._stopping.set()
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self.sim.close()
        for g in self.ground.links:
            closing = g.link.close()
            if asyncio.iscoroutine(closing):
                await closing
        if self.config.signing is not None:
            self.config.signing.close()  # the last timestamp, for the restart
        self.flight_log.close()

    async def wait_stopped(self) -> None:
        """Wait until :meth:`request_stop` is called."""
        await self._stopping.wait()

    def request_stop(self) -> None:
        """Ask the process to stop."""
        self._stopping.set()
