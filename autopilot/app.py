"""The autopilot process: the bounded law at the AHRS rate, between a simulator and GCSs.

Wiring only; the arithmetic is in :mod:`autopilot.controller`, the reference rules in
:mod:`autopilot.target`, the timing in :mod:`autopilot.perf`.

- Simulator link (TCP client, PX4's port 4560): every ATTITUDE_QUATERNION (the AHRS
  sample) runs one control step and is answered by HIL_ACTUATOR_CONTROLS (motor commands
  0..1 in ``controls[0..3]``, the armed bit in ``mode``, ``flags`` bit 0 in lockstep,
  ``time_usec`` echoing the sample's simulated time from the HIL_STATE_QUATERNION that
  precedes it).  The connection is retried until the simulator is there.
- Ground-station links (UDP, as PX4: local 18570 to 14550 for GCSs, local 14580 to 14540
  for offboard APIs), each answering whoever talks to it.
- Time: in lockstep the clock is the samples' time (:class:`~autopilot.clock.SampleClock`);
  otherwise the wall clock.  The same code runs in both.
- Watchdog (real time): no AHRS sample for 3 periods is a fault: the motors are stopped
  (commands 0, the safe state of a multirotor that has lost its attitude) and a STATUSTEXT
  sent; the fault clears, with another STATUSTEXT, when samples return.  In lockstep the
  simulator cannot run ahead of the autopilot, so no sample is ever missing in simulated
  time and the watchdog is off.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from autopilot import quaternion as quat
from autopilot.clock import Clock, SampleClock, WallClock
from autopilot.controller import AttitudeController, ControlOutput
from autopilot.law import BoundedLaw, Gains, lyapunov_w_scalar
from autopilot.perf import LoopTiming
from autopilot.target import AttitudeTarget, TargetRejected, apply_set_attitude_target
from mavlink_dialect import mavlink
from mavlink_dialect.links import Address, Link, TcpLink, UdpLink
from sitl.vehicle import Vehicle

log = logging.getLogger("autopilot")

WATCHDOG_PERIODS = 3
HEARTBEAT_INTERVAL_US = 1_000_000
SIM_RETRY_S = 0.2
_ZERO4 = (0.0, 0.0, 0.0, 0.0)
_MAV = mavlink


@dataclass(slots=True)
class AutopilotConfig:
    """Everything the process is started with."""

    vehicle: Vehicle
    gains: Gains = field(default_factory=Gains.paper)
    system_id: int = 1
    component_id: int = 1
    sim: Address = ("127.0.0.1", 4560)
    lockstep: bool = False
    gcs_local: Address = ("127.0.0.1", 18570)
    gcs_remote: Address | None = ("127.0.0.1", 14550)
    api_local: Address = ("127.0.0.1", 14580)
    api_remote: Address | None = ("127.0.0.1", 14540)


@dataclass(slots=True)
class Sample:
    """The latest AHRS sample and the simulated time it was taken at."""

    q: tuple[float, float, float, float] = quat.IDENTITY
    omega_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sim_time_us: int = 0
    received_us: int | None = None


class Autopilot:
    """The autopilot process: one instance per vehicle."""

    def __init__(self, config: AutopilotConfig) -> None:
        self.config = config
        self.vehicle = config.vehicle
        self.period_s = config.vehicle.control_period_s
        self.clock: Clock = SampleClock() if config.lockstep else WallClock()
        self.wall = WallClock()
        self.timing = LoopTiming(self.period_s)
        self.law = BoundedLaw(config.gains)
        self.controller = AttitudeController(self.law, config.vehicle.geometry)
        self.max_thrust_n = 4.0 * config.vehicle.geometry.thrust_coeff_n_s2 \
            * config.vehicle.geometry.max_speed_rad_s**2
        self.target = AttitudeTarget(thrust=self.hover_thrust)
        self.armed = False
        self.fault_watchdog = False
        self.sample = Sample()
        self.last_output: ControlOutput | None = None
        self.sim_link: TcpLink | None = None
        self.gcs_links: list[UdpLink] = []
        self._sim_time_us = 0
        self._last_heartbeat_us: int | None = None
        self._tasks: list[asyncio.Task[Any]] = []
        self._stopping = asyncio.Event()
        self._on_step: list[Callable[[Autopilot], None]] = []

    # ----------------------------------------------------------------- quantities
    @property
    def hover_thrust(self) -> float:
        """Normalised thrust that holds the vehicle's weight (0..1)."""
        return min(1.0, self.vehicle.hover_thrust_n / self.max_thrust_n)

    @property
    def now_us(self) -> int:
        """Autopilot time (us): simulated in lockstep, wall otherwise."""
        return self.clock.now_us()

    @property
    def time_boot_ms(self) -> int:
        """Autopilot time in ms, as MAVLink's ``time_boot_ms``."""
        return self.now_us // 1000

    def set_gains(self, gains: Gains) -> None:
        """Use new gains (already validated by :class:`Gains`) from the next step on."""
        self.law = BoundedLaw(gains)
        self.controller = AttitudeController(self.law, self.vehicle.geometry)

    # ----------------------------------------------------------------- telemetry
    def broadcast(self, msg: Any) -> None:
        """Send ``msg`` on every ground-station link (encoded once)."""
        frame: bytes | None = None
        for link in self.gcs_links:
            if frame is None:
                frame = link.encode(msg)
            link.send_bytes(frame)

    def statustext(self, severity: int, text: str, link: Link | None = None,
                   address: Address | None = None) -> None:
        """A STATUSTEXT to every ground station (or one), also written to the log."""
        log.log(logging.WARNING if severity <= _MAV.MAV_SEVERITY_WARNING else logging.INFO,
                "%s", text)
        msg = _MAV.MAVLink_statustext_message(severity, text[:50].encode())
        if link is not None:
            link.send_to(msg, address)
        else:
            self.broadcast(msg)

    def heartbeat_message(self) -> Any:
        """HEARTBEAT of this vehicle."""
        base = _MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _MAV.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= _MAV.MAV_MODE_FLAG_SAFETY_ARMED
        if self.fault_watchdog:
            status = _MAV.MAV_STATE_CRITICAL
        else:
            status = _MAV.MAV_STATE_ACTIVE if self.armed else _MAV.MAV_STATE_STANDBY
        return _MAV.MAVLink_heartbeat_message(
            _MAV.MAV_TYPE_QUADROTOR, _MAV.MAV_AUTOPILOT_PX4, base, 0, status, 3)

    def _periodic(self, now_us: int) -> None:
        if self._last_heartbeat_us is None or now_us - self._last_heartbeat_us \
                >= HEARTBEAT_INTERVAL_US or now_us < self._last_heartbeat_us:
            self._last_heartbeat_us = now_us
            self.broadcast(self.heartbeat_message())

    def controller_status_message(self, out: ControlOutput, now_us: int) -> Any:
        """BA_CONTROLLER_STATUS for one step."""
        gains = self.law.gains
        demand = out.law.demand_nm
        gamma = out.law.gamma_nm
        saturated = 0
        for i in range(3):
            if abs(demand[i]) > gains.gamma_max_nm[i]:
                saturated |= 1 << i
        fault = (1 if out.law.fault else 0) | (2 if self.fault_watchdog else 0)
        q_e = quat.error(self.sample.q, self.target.q)
        w = lyapunov_w_scalar(q_e, self.sample.omega_rad_s, self.vehicle.inertia_kg_m2,
                              gains.kappa, sign_selection=self.law.sign_selection)
        t = self.timing
        return _MAV.MAVLink_ba_controller_status_message(
            now_us, [0.0 if math.isnan(d) else d for d in demand], list(gamma), saturated,
            fault, gains.kappa, float(w), _nan0(t.mean_s), _nan0(t.min_s if t.count else 0.0),
            t.max_s, _nan0(t.rms_error_s), t.late_count, t.count)

    # ----------------------------------------------------------------- control step
    def control_step(self) -> ControlOutput:
        """Run the law on the latest sample and answer the simulator."""
        now = self.now_us
        self.timing.record(now)
        s = self.sample
        target = self.target
        out = self.controller.step(s.q, s.omega_rad_s, target.q, target.thrust * self.max_thrust_n)
        commands = out.motor_commands if self.armed else _ZERO4
        self.send_actuators(commands, s.sim_time_us)
        self.last_output = out
        self.broadcast(_MAV.MAVLink_attitude_quaternion_message(
            self.time_boot_ms, *s.q, *s.omega_rad_s, [0.0, 0.0, 0.0, 0.0]))
        self.broadcast(self.controller_status_message(out, now))
        self._periodic(now)
        for hook in self._on_step:
            hook(self)
        return out

    def send_actuators(self, commands: tuple[float, float, float, float], sim_time_us: int) -> None:
        """HIL_ACTUATOR_CONTROLS to the simulator."""
        if self.sim_link is None:
            return
        mode = _MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            mode |= _MAV.MAV_MODE_FLAG_SAFETY_ARMED
        controls = [*commands, *([0.0] * 12)]
        self.sim_link.send(_MAV.MAVLink_hil_actuator_controls_message(
            sim_time_us, controls, mode, 1 if self.config.lockstep else 0))

    # ----------------------------------------------------------------- simulator side
    def on_sim_message(self, msg: Any) -> None:
        """Handle one message from the simulator."""
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            self._sim_time_us = msg.time_usec
            self.broadcast(msg)
        elif kind == "ATTITUDE_QUATERNION":
            sim_us = self._sim_time_us
            if sim_us // 1000 != msg.time_boot_ms:
                sim_us = msg.time_boot_ms * 1000
            if isinstance(self.clock, SampleClock):
                self.clock.set_us(sim_us)
            q = (msg.q1, msg.q2, msg.q3, msg.q4)
            self.sample = Sample(q, (msg.rollspeed, msg.pitchspeed, msg.yawspeed), sim_us,
                                 self.now_us)
            if self.fault_watchdog:
                self.fault_watchdog = False
                self.statustext(_MAV.MAV_SEVERITY_NOTICE, "AHRS: samples resumed")
            self.control_step()
        elif kind == "STATUSTEXT":
            self.broadcast(msg)

    async def _sim_session(self) -> None:
        host, port = self.config.sim
        loop = asyncio.get_running_loop()
        while not self._stopping.is_set():
            try:
                _, link = await loop.create_connection(
                    lambda: TcpLink("sim", self.config.system_id, self.config.component_id,
                                    self._on_sim_link_message), host, port)
            except OSError:
                await asyncio.sleep(SIM_RETRY_S)
                continue
            self.sim_link = link
            self.timing.restart()
            log.info("connected to simulator tcp:%s:%d", host, port)
            await link.wait_closed()
            self.sim_link = None
            log.warning("simulator connection closed")
            await asyncio.sleep(SIM_RETRY_S)

    def _on_sim_link_message(self, msg: Any, link: Link, peer: Address | None) -> None:
        self.on_sim_message(msg)

    async def _watchdog(self) -> None:
        timeout_us = int(WATCHDOG_PERIODS * self.period_s * 1e6)
        while not self._stopping.is_set():
            await asyncio.sleep(self.period_s)
            now = self.now_us
            last = self.sample.received_us
            stale = last is None or now - last > timeout_us
            if stale and not self.fault_watchdog and last is not None:
                self.fault_watchdog = True
                self.timing.restart()
                self.statustext(_MAV.MAV_SEVERITY_CRITICAL,
                                "AHRS: no sample for 3 periods: motors stopped")
            if self.fault_watchdog:
                self.send_actuators(_ZERO4, self.sample.sim_time_us)
            if stale:
                self._periodic(self.wall.now_us() if self.config.lockstep else now)

    async def _idle_heartbeat(self) -> None:
        """Heartbeat on the wall clock while no sample drives the loop (lockstep)."""
        while not self._stopping.is_set():
            await asyncio.sleep(HEARTBEAT_INTERVAL_US * 1e-6)
            last = self.sample.received_us
            if self.sim_link is None or last is None:
                self.broadcast(self.heartbeat_message())

    # ----------------------------------------------------------------- GCS side
    def on_gcs_message(self, msg: Any, link: Link, address: Address | None) -> None:
        """Handle one message from a ground station."""
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            self.handle_set_attitude_target(msg, link, address)
        elif kind == "COMMAND_LONG":
            self.handle_command(msg, link, address)
        elif kind == "BA_DISTURBANCE":
            if self.sim_link is not None and msg.target_system in (0, self.config.system_id):
                self.sim_link.send(msg)

    def _for_us(self, msg: Any) -> bool:
        return getattr(msg, "target_system", 0) in (0, self.config.system_id)

    def handle_set_attitude_target(self, msg: Any, link: Link, address: Address | None) -> None:
        """Apply a SET_ATTITUDE_TARGET; a bad one is reported and the old reference kept."""
        if not self._for_us(msg):
            return
        try:
            self.target, warnings = apply_set_attitude_target(
                self.target, type_mask=msg.type_mask, q=msg.q,
                body_rates_rad_s=(msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
                thrust=msg.thrust, thrust_body=getattr(msg, "thrust_body", None),
                now_us=self.now_us)
        except TargetRejected as exc:
            self.statustext(_MAV.MAV_SEVERITY_WARNING, f"attitude target rejected: {exc}",
                            link, address)
            return
        for text in warnings:
            self.statustext(_MAV.MAV_SEVERITY_INFO, text, link, address)

    def ack(self, link: Link, address: Address | None, command: int, result: int,
            msg: Any = None) -> None:
        """COMMAND_ACK to the sender of a command."""
        system = getattr(msg, "get_srcSystem", lambda: 0)()
        component = getattr(msg, "get_srcComponent", lambda: 0)()
        link.send_to(_MAV.MAVLink_command_ack_message(command, result, 0, 0, system, component),
                     address)

    def handle_command(self, msg: Any, link: Link, address: Address | None) -> None:
        """COMMAND_LONG: ARM_DISARM here; anything else is UNSUPPORTED."""
        if not self._for_us(msg) or msg.target_component not in (0, self.config.component_id):
            return
        if msg.command == _MAV.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self.arm_disarm(msg.param1, msg.param2)
        else:
            result = _MAV.MAV_RESULT_UNSUPPORTED
        self.ack(link, address, msg.command, result, msg)

    def arm_disarm(self, param1: float, param2: float) -> int:
        """Arm (param1 = 1) or disarm (0); arming needs recent AHRS data."""
        if not math.isfinite(param1) or param1 not in (0.0, 1.0):
            return _MAV.MAV_RESULT_DENIED
        if param1 == 1.0:
            if self.sample.received_us is None or self.fault_watchdog:
                self.statustext(_MAV.MAV_SEVERITY_CRITICAL, "arming denied: no AHRS data")
                return _MAV.MAV_RESULT_TEMPORARILY_REJECTED
            if not self.armed:
                self.armed = True
                self.statustext(_MAV.MAV_SEVERITY_INFO, "armed")
        elif self.armed:
            self.armed = False
            self.statustext(_MAV.MAV_SEVERITY_INFO, "disarmed")
        return _MAV.MAV_RESULT_ACCEPTED

    # ----------------------------------------------------------------- lifecycle
    async def start(self) -> None:
        """Open the links and start the tasks."""
        cfg = self.config
        for name, local, remote in (("gcs", cfg.gcs_local, cfg.gcs_remote),
                                    ("api", cfg.api_local, cfg.api_remote)):
            link = UdpLink(name, cfg.system_id, cfg.component_id, self.on_gcs_message,
                           local=local, remote=remote)
            self.gcs_links.append(await link.open())
        self._tasks = [asyncio.create_task(self._sim_session(), name="sim"),
                       asyncio.create_task(self._idle_heartbeat(), name="heartbeat")]
        if not cfg.lockstep:
            self._tasks.append(asyncio.create_task(self._watchdog(), name="watchdog"))

    async def stop(self) -> None:
        """Stop the tasks and close the links."""
        self._stopping.set()
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        if self.sim_link is not None:
            self.sim_link.close()
        for link in self.gcs_links:
            link.close()

    async def run_until_stopped(self) -> None:
        """Start, then wait until :meth:`request_stop`."""
        await self.start()
        try:
            await self._stopping.wait()
        finally:
            await self.stop()

    def request_stop(self) -> None:
        """Ask :meth:`run_until_stopped` to return."""
        self._stopping.set()


def _nan0(value: float) -> float:
    return 0.0 if not math.isfinite(value) else value
