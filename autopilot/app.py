"""The autopilot process: the bounded law at the AHRS rate, between a simulator and GCSs.

Wiring only; the arithmetic is in :mod:`autopilot.controller`, the reference rules in
:mod:`autopilot.target` and :mod:`autopilot.modes`, the parameters in
:mod:`autopilot.params`, the stream rates in :mod:`autopilot.streams`, the messages in
:mod:`autopilot.telemetry`, the timing in :mod:`autopilot.perf`.

- Simulator link (TCP client, PX4's port 4560): every ATTITUDE_QUATERNION (the AHRS
  sample) runs one control step and is answered by HIL_ACTUATOR_CONTROLS (motor commands
  0..1 in ``controls[0..3]``, the armed bit in ``mode``, ``flags`` bit 0 in lockstep,
  ``time_usec`` echoing the sample's simulated time from the HIL_STATE_QUATERNION that
  precedes it).  The connection is retried until the simulator is there.
- Ground-station links (UDP, as PX4: local 18570 to 14550 for GCSs with PX4's "normal"
  stream rates, local 14580 to 14540 for offboard APIs with the "onboard" rates), each
  answering whoever talks to it; several ground stations at once.
- Time: in lockstep the clock is the samples' time (:class:`~autopilot.clock.SampleClock`);
  otherwise the wall clock.  The same code runs in both.
- Modes (PX4's numbers): STABILIZED holds level with the heading at entry, OFFBOARD
  follows SET_ATTITUDE_TARGET (entered only while setpoints stream; back to STABILIZED
  after ``COM_OF_LOSS_T`` without one), HOLD (AUTO.LOITER, what MAVSDK's offboard.stop()
  asks for) holds level like STABILIZED.
- Watchdog (real time): no AHRS sample for 3 periods is a fault: the motors are stopped
  (commands 0, the safe state of a multirotor that has lost its attitude) and a STATUSTEXT
  sent; the fault clears, with another STATUSTEXT, when samples return.  In lockstep the
  simulator cannot run ahead of the autopilot, so no sample is ever missing in simulated
  time and the watchdog is off.
- Disarming is allowed in the air (it stops the motors, as a kill switch would): the
  vehicle has no land detector of its own.
- Flight log: every frame sent and received on every link goes to a .tlog (standard
  format, autopilot clock timestamps: simulated time in lockstep).  Per control step, in
  this order: the simulator's HIL_STATE_QUATERNION and ATTITUDE_QUATERNION (the sample),
  the HIL_ACTUATOR_CONTROLS answer, the ATTITUDE_TARGET the law tracked and the
  BA_CONTROLLER_STATUS (logged every step whatever the stream rates), then the streamed
  telemetry; every parameter is logged at the start and on each change.  That is what
  ``gcs check-replay`` needs to re-run the law exactly.
"""

from __future__ import annotations

import array
import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from airframe.vehicle import Vehicle
from autopilot import quaternion as quat
from autopilot import telemetry as tm
from autopilot.clock import Clock, SampleClock, WallClock
from autopilot.controller import AttitudeController, ControlOutput
from autopilot.gain_params import ATT_GAIN_NAMES
from autopilot.law import BoundedLaw, Gains, lyapunov_w_scalar
from autopilot.modes import FlightMode, ModeManager, from_do_set_mode, from_set_mode
from autopilot.params import ParamStore
from autopilot.perf import LoopTiming
from autopilot.streams import DISABLED, LinkKind, StreamTable
from autopilot.target import AttitudeTarget, TargetRejected, apply_set_attitude_target
from mavlink_dialect import mavlink
from mavlink_dialect.constants import FORCE_ARM_DISARM_MAGIC, height_above_home_m
from mavlink_dialect.links import Address, Link, TcpLink, UdpLink, encode, make_codec
from mavlink_dialect.params_wire import as_integer
from mavlink_dialect.statustext import statustext_messages

log = logging.getLogger("autopilot")

WATCHDOG_PERIODS = 3
IDLE_HEARTBEAT_S = 1.0
SIM_RETRY_S = 0.2
_ZERO4 = (0.0, 0.0, 0.0, 0.0)
_M = mavlink
# Requested by QGroundControl; we cannot send them, so UNSUPPORTED (never ACCEPTED).
_UNSENDABLE = frozenset({395, 397, 435})  # COMPONENT_INFORMATION, _METADATA, AVAILABLE_MODES
# Messages that report the AHRS sample: not sent (nor ACCEPTED on request) before one.
_NEEDS_SAMPLE = frozenset({_M.MAVLINK_MSG_ID_ATTITUDE, _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                           _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS})
FTP_NAK = 129
FTP_ERR_FILE_NOT_FOUND = 10


def _f32(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(array.array("f", values).tolist())


@dataclass(slots=True)
class AutopilotConfig:
    """Everything the process is started with."""

    vehicle: Vehicle
    gains: Gains = field(default_factory=Gains.paper)
    system_id: int | None = 1
    """MAVLink system id; None: the ``MAV_SYS_ID`` parameter (of the params file), else 1."""
    component_id: int = 1
    sim: Address = ("127.0.0.1", 4560)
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


@dataclass(slots=True)
class Sample:
    """The latest AHRS sample and the simulated time it was taken at."""

    q: tuple[float, float, float, float] = quat.IDENTITY
    omega_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sim_time_us: int = 0
    received_us: int | None = None


@dataclass(slots=True)
class GcsLink:
    """A ground-station link (UDP, or another transport) and its stream table."""

    link: Any
    streams: StreamTable


class Autopilot:
    """The autopilot process: one instance per vehicle."""

    def __init__(self, config: AutopilotConfig) -> None:
        self.config = config
        self.vehicle = config.vehicle
        self.period_s = config.vehicle.control_period_s
        self.clock: Clock = SampleClock() if config.lockstep else WallClock()
        self.wall = WallClock()
        self.timing = LoopTiming(self.period_s)
        geo = config.vehicle.geometry
        self.max_thrust_n = 4.0 * geo.thrust_coeff_n_s2 * geo.max_speed_rad_s**2
        self.params = ParamStore.for_vehicle(
            hover_thrust=min(1.0, config.vehicle.hover_thrust_n / self.max_thrust_n),
            gains=config.gains, system_id=config.system_id or 1)
        self.param_warnings: list[str] = []
        if config.params_file is not None:
            self.param_warnings = self.params.load(config.params_file)
        if config.system_id is None:  # MAV_SYS_ID "takes effect at restart": here
            config.system_id = int(self.params.value("MAV_SYS_ID"))
        self.law = BoundedLaw(self.params.gains(), sign_selection=self.params.sign_selection)
        self.controller = AttitudeController(self.law, geo)
        self.modes = ModeManager()
        self.modes.set_offboard_timeout_s(float(self.params.value("COM_OF_LOSS_T")))
        self.params.on_change(self._param_changed)
        self.target = AttitudeTarget(thrust=self.hover_thrust)
        self.last_setpoint_us: int | None = None
        self.armed = False
        self.fault_watchdog = False
        self.sample = Sample()
        self.last_output: ControlOutput | None = None
        self.commands = _ZERO4
        self.q_ref: quat.Quat = quat.IDENTITY
        self.thrust = self.hover_thrust
        self.truth: Any = None
        self.home: tuple[int, int, int] | None = None
        self.load = 0.0
        self.sim_link: TcpLink | None = None
        self.gcs: list[GcsLink] = []
        self.tlog: Any = None
        self._log_codec = make_codec(config.system_id, config.component_id)
        self._sim_time_us = 0
        self._statustext_id = 0
        self._last_step_wall = time.monotonic()
        self._tasks: list[asyncio.Task[Any]] = []
        self._stopping = asyncio.Event()
        self._on_step: list[Callable[[Autopilot], None]] = []

    # ----------------------------------------------------------------- quantities
    @property
    def hover_thrust(self) -> float:
        """Normalised hover thrust, ``MPC_THR_HOVER`` (0..1)."""
        return float(self.params.value("MPC_THR_HOVER"))

    @property
    def gcs_links(self) -> list[Any]:
        """The ground-station links (UDP first, then any extra transport such as Zenoh)."""
        return [g.link for g in self.gcs]

    @property
    def now_us(self) -> int:
        """Autopilot time (us): simulated in lockstep, wall otherwise."""
        return self.clock.now_us()

    @property
    def time_boot_ms(self) -> int:
        """Autopilot time in ms, as MAVLink's ``time_boot_ms`` (uint32: wraps at 49.7 days)."""
        return (self.now_us // 1000) % 2**32

    @property
    def mode(self) -> FlightMode:
        """Current flight mode."""
        return self.modes.mode

    def _param_changed(self, name: str, value: float) -> None:
        if name in ATT_GAIN_NAMES or name == "ATT_SIGN_SEL":
            self.law = BoundedLaw(self.params.gains(), sign_selection=self.params.sign_selection)
            self.controller = AttitudeController(self.law, self.vehicle.geometry)
        elif name == "COM_OF_LOSS_T":
            self.modes.set_offboard_timeout_s(float(value))

    # ----------------------------------------------------------------- logging
    def open_log(self) -> None:
        """Start the flight log in ``log_dir`` (one file per run)."""
        if self.config.log_dir is None:
            return
        from mavlink_dialect.tlog import TlogWriter

        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        path = Path(self.config.log_dir) / f"{stamp}-sys{self.config.system_id}.tlog"
        n = 1
        while path.exists():
            n += 1
            path = path.with_name(f"{stamp}-sys{self.config.system_id}-{n}.tlog")
        self.tlog = TlogWriter(path)
        log.info("logging to %s", path)
        for i in range(self.params.count):
            self._log(encode(self._log_codec, self._param_value(i)))

    def _log(self, frame: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(self.now_us, frame)

    # ----------------------------------------------------------------- sending
    def broadcast(self, msg: Any, stream: int | None = None) -> None:
        """Send ``msg`` on every ground-station link (encoded once) and log it.

        With ``stream``, only on the links where that stream is enabled (STATUSTEXT: the
        texts go out as they occur; SET_MESSAGE_INTERVAL -1 stops them on a link).
        """
        logged = False
        for g in self.gcs:
            if stream is not None and g.streams.interval_us(stream) == DISABLED:
                continue
            frame = g.link.encode(msg)  # each link its own sequence numbers
            g.link.send_bytes(frame)
            if not logged:
                self._log(frame)
                logged = True

    def reply(self, msg: Any, link: Link, address: Address | None) -> None:
        """Send ``msg`` to one peer of one link, and log it."""
        frame = link.encode(msg)
        if isinstance(link, UdpLink) and address is not None:
            link.send_frame_to(frame, address)
        else:
            link.send_bytes(frame)
        self._log(frame)

    def statustext(self, severity: int, text: str, link: Link | None = None,
                   address: Address | None = None) -> None:
        """A STATUSTEXT to every ground station (or to one), also written to the log."""
        log.log(logging.WARNING if severity <= _M.MAV_SEVERITY_WARNING else logging.INFO,
                "%s", text)
        self._statustext_id = self._statustext_id % 65535 + 1
        for msg in statustext_messages(severity, text, self._statustext_id):
            if link is not None:
                self.reply(msg, link, address)
            else:
                self.broadcast(msg, _M.MAVLINK_MSG_ID_STATUSTEXT)

    def build(self, msg_id: int) -> Any:
        """The current value of a telemetry message, or None if it cannot be sent now."""
        now_ms = self.time_boot_ms
        s = self.sample
        no_sample = s.received_us is None
        if no_sample and msg_id in _NEEDS_SAMPLE:
            return None
        if msg_id == _M.MAVLINK_MSG_ID_HEARTBEAT:
            return tm.heartbeat(self.mode, armed=self.armed, critical=self.fault_watchdog)
        if msg_id == _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return tm.attitude_quaternion(now_ms, s.q, s.omega_rad_s)
        if msg_id == _M.MAVLINK_MSG_ID_ATTITUDE:
            return tm.attitude(now_ms, s.q, s.omega_rad_s)
        if msg_id == _M.MAVLINK_MSG_ID_ATTITUDE_TARGET:
            return tm.attitude_target(now_ms, self.q_ref, self.thrust)
        if msg_id == _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS:
            return self.controller_status_message() if self.last_output else None
        if msg_id == _M.MAVLINK_MSG_ID_SYS_STATUS:
            return tm.sys_status(load=self.load, ahrs_healthy=not self.fault_watchdog
                                 and s.received_us is not None)
        if msg_id == _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            alt = None if self.truth is None or self.home is None \
                else height_above_home_m(self.truth.alt)
            return tm.extended_sys_state(alt, armed=self.armed)
        if msg_id == _M.MAVLINK_MSG_ID_HOME_POSITION:
            return tm.home_position(*self.home) if self.home is not None else None
        if msg_id == _M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS:
            return tm.actuator_output_status(self.now_us, self.commands)
        if msg_id == _M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            return tm.servo_output_raw(self.now_us, self.commands)
        if msg_id == _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
            return self.truth
        if msg_id == _M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return _M.MAVLink_system_time_message(int(time.time() * 1e6), now_ms % 2**32)
        if msg_id == _M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return tm.autopilot_version(self.config.system_id)
        if msg_id == _M.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            return tm.protocol_version()
        return None

    def send_streams(self, now_us: int, step: dict[int, Any] | None = None) -> None:
        """Send every message that is due on each link (each built and encoded once)."""
        built: dict[int, Any] = dict(step) if step is not None else {}
        logged = set(built)  # the step's messages are in the log already
        for g in self.gcs:
            for msg_id in g.streams.due_all(now_us):
                if msg_id not in built:
                    built[msg_id] = self.build(msg_id)
                msg = built[msg_id]
                if msg is None:
                    continue
                frame = g.link.encode(msg)  # each link its own sequence numbers
                g.link.send_bytes(frame)
                if msg_id not in logged:
                    self._log(frame)
                    logged.add(msg_id)

    def controller_status_message(self) -> Any:
        """BA_CONTROLLER_STATUS of the last step."""
        out = self.last_output
        assert out is not None
        gains = self.law.gains
        demand = out.law.demand_nm
        saturated = 0
        for i in range(3):
            if abs(demand[i]) > gains.gamma_max_nm[i]:
                saturated |= 1 << i
        fault = (1 if out.law.fault else 0) | (2 if self.fault_watchdog else 0)
        q_e = quat.error(self.sample.q, self.q_ref)
        w = lyapunov_w_scalar(q_e, self.sample.omega_rad_s, self.vehicle.inertia_kg_m2,
                              gains.kappa, sign_selection=self.law.sign_selection)
        t = self.timing
        return _M.MAVLink_ba_controller_status_message(
            self.now_us, [0.0 if math.isnan(d) else d for d in demand], list(out.law.gamma_nm),
            saturated, fault, gains.kappa, w if math.isfinite(w) else 0.0, _nan0(t.mean_s),
            _nan0(t.min_s) if t.count else 0.0, t.max_s, _nan0(t.rms_error_s), t.late_count,
            t.count)

    # ----------------------------------------------------------------- control step
    def control_step(self) -> ControlOutput:
        """Run the law on the latest sample, answer the simulator, send telemetry."""
        wall0 = time.perf_counter()
        now = self.now_us
        self.timing.record(now)
        s = self.sample
        text = self.modes.tick(now, self.last_setpoint_us, s.q)
        if text:
            self.statustext(_M.MAV_SEVERITY_WARNING, text)
        if self.modes.mode is FlightMode.OFFBOARD:
            self.q_ref, self.thrust = self.target.q, self.target.thrust
        else:
            self.q_ref, self.thrust = self.modes.hold_q, self.hover_thrust
        out = self.controller.step(s.q, s.omega_rad_s, self.q_ref,
                                   self.thrust * self.max_thrust_n)
        self.commands = out.motor_commands if self.armed else _ZERO4
        self.send_actuators(self.commands, s.sim_time_us)
        self.last_output = out
        step: dict[int, Any] = {}
        if self.tlog is not None:
            # Logged every step (whatever the stream rates) for gcs check-replay.
            target = tm.attitude_target(self.time_boot_ms, self.q_ref, self.thrust)
            status = self.controller_status_message()
            step = {_M.MAVLINK_MSG_ID_ATTITUDE_TARGET: target,
                    _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS: status}
            self.tlog.write(now, encode(self._log_codec, target))
            self.tlog.write(now, encode(self._log_codec, status))
        self.send_streams(now, step)
        for hook in self._on_step:
            hook(self)
        self._last_step_wall = time.monotonic()
        self.load = (time.perf_counter() - wall0) / self.period_s
        return out

    def send_actuators(self, commands: tuple[float, float, float, float], sim_time_us: int) -> None:
        """HIL_ACTUATOR_CONTROLS to the simulator."""
        if self.sim_link is None:
            return
        mode = _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            mode |= _M.MAV_MODE_FLAG_SAFETY_ARMED
        msg = _M.MAVLink_hil_actuator_controls_message(
            sim_time_us, [*commands, *([0.0] * 12)], mode, 1 if self.config.lockstep else 0)
        frame = self.sim_link.encode(msg)
        self.sim_link.send_bytes(frame)
        self._log(frame)

    def send_to_sim(self, msg: Any) -> bool:
        """Forward a message to the simulator; False when it is not connected."""
        if self.sim_link is None or not self.sim_link.connected:
            return False
        frame = self.sim_link.encode(msg)
        self.sim_link.send_bytes(frame)
        self._log(frame)
        return True

    # ----------------------------------------------------------------- simulator side
    def on_sim_message(self, msg: Any) -> None:
        """Handle one message from the simulator (logged once the clock has its time)."""
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            self._sim_time_us = msg.time_usec
            if isinstance(self.clock, SampleClock):
                self.clock.set_us(msg.time_usec)
            self._log(msg.get_msgbuf())
            self.truth = msg
            if self.home is None:
                self.home = (msg.lat, msg.lon, msg.alt)
        elif kind == "ATTITUDE_QUATERNION":
            sim_us = self._sim_time_us
            if (sim_us // 1000) % 2**32 != msg.time_boot_ms:  # no HIL_STATE for this sample
                sim_us = msg.time_boot_ms * 1000
            if isinstance(self.clock, SampleClock):
                self.clock.set_us(sim_us)
            self._log(msg.get_msgbuf())
            self.sample = Sample((msg.q1, msg.q2, msg.q3, msg.q4),
                                 (msg.rollspeed, msg.pitchspeed, msg.yawspeed), sim_us,
                                 self.now_us)
            if self.fault_watchdog:
                self.fault_watchdog = False
                self.statustext(_M.MAV_SEVERITY_NOTICE, "AHRS: samples resumed")
            self.control_step()
        else:
            self._log(msg.get_msgbuf())
            if kind == "STATUSTEXT":
                self.broadcast(msg, _M.MAVLINK_MSG_ID_STATUSTEXT)

    async def _sim_session(self) -> None:
        host, port = self.config.sim
        loop = asyncio.get_running_loop()
        while not self._stopping.is_set():
            try:
                # on_open: the simulator's first sample may arrive before this task resumes.
                _, link = await loop.create_connection(
                    lambda: TcpLink("sim", self.config.system_id, self.config.component_id,
                                    self._on_sim_link_message, on_open=self._sim_connected),
                    host, port)
            except OSError:
                await asyncio.sleep(SIM_RETRY_S)
                continue
            log.info("connected to simulator tcp:%s:%d", host, port)
            await link.wait_closed()
            self.sim_link = None
            log.warning("simulator connection closed")
            await asyncio.sleep(SIM_RETRY_S)

    def _sim_connected(self, link: TcpLink) -> None:
        self.sim_link = link
        self.timing.restart()
        if isinstance(self.clock, SampleClock):
            # A new simulator may start its time again from 0: so does the lockstep clock.
            self.clock.reset()
            self.last_setpoint_us = None
            self._sim_time_us = 0
            for g in self.gcs:
                g.streams.restart()

    def _on_sim_link_message(self, msg: Any, link: Link, peer: Address | None) -> None:
        self.on_sim_message(msg)

    async def _watchdog(self) -> None:
        timeout_us = int(WATCHDOG_PERIODS * self.period_s * 1e6)
        while not self._stopping.is_set():
            await asyncio.sleep(self.period_s)
            now = self.now_us
            last = self.sample.received_us
            if last is not None and now - last > timeout_us and not self.fault_watchdog:
                self.fault_watchdog = True
                self.timing.restart()
                self.statustext(_M.MAV_SEVERITY_CRITICAL,
                                "AHRS: no sample for 3 periods: motors stopped")
            if self.fault_watchdog:
                self.commands = _ZERO4
                self.send_actuators(_ZERO4, self.sample.sim_time_us)
                self.send_streams(now)  # HEARTBEAT (CRITICAL) and the rest go on

    async def _idle(self) -> None:
        """While no sample drives the loop: heartbeat and streams on the wall clock."""
        while not self._stopping.is_set():
            await asyncio.sleep(IDLE_HEARTBEAT_S)
            if time.monotonic() - self._last_step_wall >= IDLE_HEARTBEAT_S:
                self.broadcast(self.build(_M.MAVLINK_MSG_ID_HEARTBEAT))
                self.broadcast(self.build(_M.MAVLINK_MSG_ID_SYS_STATUS))

    # ----------------------------------------------------------------- GCS side
    def on_gcs_message(self, msg: Any, link: Link, address: Address | None) -> None:
        """Handle one message from a ground station."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return
        self._log(msg.get_msgbuf())
        handler(self, msg, link, address)

    def _for_us(self, msg: Any, component: bool = True) -> bool:
        if getattr(msg, "target_system", 0) not in (0, self.config.system_id):
            return False
        return not component or getattr(msg, "target_component", 0) in (
            0, self.config.component_id)

    def _set_attitude_target(self, msg: Any, link: Link, address: Address | None) -> None:
        if not self._for_us(msg):
            return
        try:
            target, warnings = apply_set_attitude_target(
                self.target, type_mask=msg.type_mask, q=msg.q,
                body_rates_rad_s=(msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
                thrust=msg.thrust, thrust_body=getattr(msg, "thrust_body", None),
                now_us=self.now_us)
        except TargetRejected as exc:
            self.statustext(_M.MAV_SEVERITY_WARNING, f"attitude target rejected: {exc}",
                            link, address)
            return
        # float32-exact, so that the logged ATTITUDE_TARGET is what the law used.
        q32 = _f32(target.q)
        self.target = AttitudeTarget(q=q32, thrust=_f32((target.thrust,))[0],  # type: ignore[arg-type]
                                     updated_us=target.updated_us)
        self.last_setpoint_us = self.now_us
        for text in warnings:
            self.statustext(_M.MAV_SEVERITY_INFO, text, link, address)

    def ack(self, msg: Any, result: int, link: Link, address: Address | None) -> None:
        """COMMAND_ACK to the sender of a command."""
        self.reply(_M.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                  msg.get_srcComponent()), link, address)

    def _command(self, msg: Any, link: Link, address: Address | None) -> None:
        if not self._for_us(msg):
            return
        if msg.get_type() == "COMMAND_INT":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x),
                      float(msg.y), msg.z)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                      msg.param6, msg.param7)
        handler = self._commands.get(msg.command)
        if handler is None:
            self.ack(msg, _M.MAV_RESULT_UNSUPPORTED, link, address)
            return
        after: list[Any] = []
        result = handler(self, params, link, after)
        self.ack(msg, result, link, address)
        for reply in after:  # the ACK first, then what was asked for
            self.reply(reply, link, address)

    def _cmd_arm(self, p: tuple[float, ...], link: Link, after: list[Any]) -> int:
        arm = p[0]
        if arm == 1.0:
            if self.sample.received_us is None or self.fault_watchdog or self.sim_link is None:
                self.statustext(_M.MAV_SEVERITY_CRITICAL, "arming denied: no AHRS data")
                return _M.MAV_RESULT_TEMPORARILY_REJECTED
            if not self.armed:
                self.armed = True
                if self.mode is not FlightMode.OFFBOARD:
                    self.modes.capture_heading(self.sample.q)
                self.statustext(_M.MAV_SEVERITY_INFO, "armed")
            return _M.MAV_RESULT_ACCEPTED
        if arm == 0.0:
            if self.armed:
                self.armed = False
                forced = p[1] == FORCE_ARM_DISARM_MAGIC
                self.statustext(_M.MAV_SEVERITY_INFO, "disarmed (forced)" if forced else "disarmed")
            return _M.MAV_RESULT_ACCEPTED
        return _M.MAV_RESULT_DENIED

    def _cmd_set_mode(self, p: tuple[float, ...], link: Link, after: list[Any]) -> int:
        return self.request_mode(from_do_set_mode(p[0], p[1], p[2]))

    def request_mode(self, request: Any) -> int:
        """Apply a parsed mode request; returns the ACK result."""
        if request.mode is None:
            self.statustext(_M.MAV_SEVERITY_WARNING, f"mode change denied: {request.reason}")
            return request.result
        transition = self.modes.request(request.mode, self.now_us, self.last_setpoint_us,
                                        self.sample.q)
        if not transition.accepted:
            self.statustext(_M.MAV_SEVERITY_WARNING, f"mode change denied: {transition.reason}")
        return transition.result

    def _cmd_request_message(self, p: tuple[float, ...], link: Link, after: list[Any]) -> int:
        msg_id = p[0]
        if not math.isfinite(msg_id) or msg_id != int(msg_id) or int(msg_id) in _UNSENDABLE:
            return _M.MAV_RESULT_UNSUPPORTED
        msg = self.build(int(msg_id))
        if msg is None:
            return _M.MAV_RESULT_UNSUPPORTED
        after.append(msg)
        return _M.MAV_RESULT_ACCEPTED

    def _cmd_message_interval(self, p: tuple[float, ...], link: Link, after: list[Any]) -> int:
        table = self._table(link)
        return _M.MAV_RESULT_DENIED if table is None else table.set_interval(p[0], p[1])

    def _cmd_get_message_interval(self, p: tuple[float, ...], link: Link,
                                  after: list[Any]) -> int:
        table = self._table(link)
        msg_id = as_integer(p[0])
        if table is None or msg_id is None or not 0 <= msg_id <= 65535:
            return _M.MAV_RESULT_DENIED
        after.append(_M.MAVLink_message_interval_message(msg_id, table.interval_us(msg_id)))
        return _M.MAV_RESULT_ACCEPTED

    def _cmd_capabilities(self, p: tuple[float, ...], link: Link, after: list[Any]) -> int:
        after.append(tm.autopilot_version(self.config.system_id))
        return _M.MAV_RESULT_ACCEPTED

    def _cmd_protocol_version(self, p: tuple[float, ...], link: Link, after: list[Any]) -> int:
        after.append(tm.protocol_version())
        return _M.MAV_RESULT_ACCEPTED

    def _cmd_home(self, p: tuple[float, ...], link: Link, after: list[Any]) -> int:
        if self.home is None:
            return _M.MAV_RESULT_TEMPORARILY_REJECTED
        after.append(tm.home_position(*self.home))
        return _M.MAV_RESULT_ACCEPTED

    def _cmd_disturbance(self, p: tuple[float, ...], link: Link, after: list[Any]) -> int:
        values = [0.0 if math.isnan(v) else v for v in p]
        if not all(math.isfinite(v) for v in values) or values[6] < 0.0:
            return _M.MAV_RESULT_DENIED
        if not self.disturb(values[0:3], values[3:6], values[6]):
            return _M.MAV_RESULT_TEMPORARILY_REJECTED
        return _M.MAV_RESULT_ACCEPTED

    def disturb(self, torque_nm: Any, force_n: Any, duration_s: float) -> bool:
        """A body-frame disturbance, now, sent to the simulator."""
        return self.send_to_sim(_M.MAVLink_ba_disturbance_message(
            self.config.system_id, 0, 0, duration_s, list(torque_nm), list(force_n), 0))

    def _table(self, link: Link) -> StreamTable | None:
        for g in self.gcs:
            if g.link is link:
                return g.streams
        return None

    # parameters
    def _param_value(self, index: int) -> Any:
        p = self.params.get_index(index)
        assert p is not None
        return _M.MAVLink_param_value_message(p.name.encode(), p.wire, int(p.type),
                                              self.params.count, p.index)

    def _param_request_list(self, msg: Any, link: Link, address: Address | None) -> None:
        if self._for_us(msg):
            for i in range(self.params.count):
                self.reply(self._param_value(i), link, address)

    def _param_name(self, raw: Any) -> str:
        text = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
        return text.split("\x00", 1)[0]

    def _param_error(self, name: str, index: int, link: Link, address: Address | None,
                     msg: Any) -> None:
        self.reply(_M.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                  name.encode()[:16], index,
                                                  _M.MAV_PARAM_ERROR_DOES_NOT_EXIST),
                   link, address)
        self.statustext(_M.MAV_SEVERITY_WARNING, f"unknown parameter {name or index}", link,
                        address)

    def _param_request_read(self, msg: Any, link: Link, address: Address | None) -> None:
        if not self._for_us(msg):
            return
        name = self._param_name(msg.param_id)
        p = self.params.get_index(msg.param_index) if msg.param_index >= 0 \
            else self.params.get(name)
        if p is None:
            self._param_error(name, msg.param_index, link, address, msg)
            return
        self.reply(self._param_value(p.index), link, address)

    def _param_set(self, msg: Any, link: Link, address: Address | None) -> None:
        if not self._for_us(msg):
            return
        name = self._param_name(msg.param_id)
        index = self.params.index_of(name)
        if index is None:
            self._param_error(name, -1, link, address, msg)
            return
        result = self.params.set_from_wire(name, msg.param_value)
        if not result.accepted:
            self.statustext(_M.MAV_SEVERITY_WARNING, f"{name}: {result.reason}", link, address)
            self.reply(self._param_value(index), link, address)
            return
        self.broadcast(self._param_value(index))
        if self.config.params_file is not None and result.changed:
            self.params.save(self.config.params_file)
        if name == "SIM_TWIST_TIME" and int(result.value or 0) > 0:
            torque = [float(self.params.value(f"SIM_TWIST_{a}")) for a in "XYZ"]
            if not self.disturb(torque, (0.0, 0.0, 0.0), int(result.value or 0) / 1000.0):
                self.statustext(_M.MAV_SEVERITY_WARNING, "SIM_TWIST: no simulator connected",
                                link, address)

    # other services
    def _set_mode(self, msg: Any, link: Link, address: Address | None) -> None:
        if msg.target_system not in (0, self.config.system_id):
            return
        result = self.request_mode(from_set_mode(msg.base_mode, msg.custom_mode))
        self.reply(_M.MAVLink_command_ack_message(_M.MAV_CMD_DO_SET_MODE, result, 0, 0,
                                                  msg.get_srcSystem(), msg.get_srcComponent()),
                   link, address)

    def _mission_request_list(self, msg: Any, link: Link, address: Address | None) -> None:
        if self._for_us(msg):
            self.reply(_M.MAVLink_mission_count_message(msg.get_srcSystem(),
                                                        msg.get_srcComponent(), 0,
                                                        msg.mission_type), link, address)

    def _mission_clear_all(self, msg: Any, link: Link, address: Address | None) -> None:
        if self._for_us(msg):
            self.reply(_M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                      _M.MAV_MISSION_ACCEPTED, msg.mission_type),
                       link, address)

    def _timesync(self, msg: Any, link: Link, address: Address | None) -> None:
        if msg.tc1 == 0:
            self.reply(_M.MAVLink_timesync_message(self.now_us * 1000, msg.ts1), link, address)

    def _ftp(self, msg: Any, link: Link, address: Address | None) -> None:
        """MAVLink FTP is not offered: NAK every request (MAVProxy then uses PARAM_*)."""
        if msg.target_system not in (0, self.config.system_id):
            return
        req = bytes(msg.payload)
        seq = int.from_bytes(req[0:2], "little")
        payload = bytearray(251)
        payload[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        payload[2] = req[2]  # session
        payload[3] = FTP_NAK
        payload[4] = 1  # size
        payload[5] = req[3]  # the request's opcode
        payload[12] = FTP_ERR_FILE_NOT_FOUND
        self.reply(_M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                             msg.get_srcComponent(),
                                                             list(payload)), link, address)

    def _disturbance(self, msg: Any, link: Link, address: Address | None) -> None:
        if msg.target_system in (0, self.config.system_id) and not self.send_to_sim(msg):
            self.statustext(_M.MAV_SEVERITY_WARNING, "disturbance: no simulator connected",
                            link, address)

    _handlers: dict[str, Callable[..., None]] = {
        "SET_ATTITUDE_TARGET": _set_attitude_target,
        "COMMAND_LONG": _command,
        "COMMAND_INT": _command,
        "PARAM_REQUEST_LIST": _param_request_list,
        "PARAM_REQUEST_READ": _param_request_read,
        "PARAM_SET": _param_set,
        "SET_MODE": _set_mode,
        "MISSION_REQUEST_LIST": _mission_request_list,
        "MISSION_CLEAR_ALL": _mission_clear_all,
        "TIMESYNC": _timesync,
        "FILE_TRANSFER_PROTOCOL": _ftp,
        "BA_DISTURBANCE": _disturbance,
    }
    _commands: dict[int, Callable[..., int]] = {
        _M.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm,
        _M.MAV_CMD_DO_SET_MODE: _cmd_set_mode,
        _M.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
        _M.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_message_interval,
        _M.MAV_CMD_GET_MESSAGE_INTERVAL: _cmd_get_message_interval,
        _M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_capabilities,
        _M.MAV_CMD_REQUEST_PROTOCOL_VERSION: _cmd_protocol_version,
        _M.MAV_CMD_GET_HOME_POSITION: _cmd_home,
        _M.MAV_CMD_BA_DISTURBANCE: _cmd_disturbance,
    }

    # ----------------------------------------------------------------- lifecycle
    async def start(self) -> None:
        """Open the links and the log, and start the tasks."""
        cfg = self.config
        loop_us = round(self.period_s * 1e6)
        for name, kind, local, remote in (
                ("gcs", LinkKind.NORMAL, cfg.gcs_local, cfg.gcs_remote),
                ("api", LinkKind.ONBOARD, cfg.api_local, cfg.api_remote)):
            link = UdpLink(name, cfg.system_id, cfg.component_id, self.on_gcs_message,
                           local=local, remote=remote)
            await link.open()
            streams = StreamTable(kind, loop_period_us=loop_us)
            self.gcs.append(GcsLink(link, streams))
        for factory in cfg.extra_links:
            link, streams = await factory(self)
            self.gcs.append(GcsLink(link, streams))
        self.open_log()
        for text in self.param_warnings:
            log.warning("params: %s", text)
        self._tasks = [asyncio.create_task(self._sim_session(), name="sim"),
                       asyncio.create_task(self._idle(), name="idle")]
        if not cfg.lockstep:
            self._tasks.append(asyncio.create_task(self._watchdog(), name="watchdog"))

    async def stop(self) -> None:
        """Stop the tasks, close the links and the log."""
        self._stopping.set()
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        if self.sim_link is not None:
            self.sim_link.close()
        for g in self.gcs:
            closing = g.link.close()
            if asyncio.iscoroutine(closing):
                await closing
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None

    async def wait_stopped(self) -> None:
        """Wait until :meth:`request_stop` is called."""
        await self._stopping.wait()

    def request_stop(self) -> None:
        """Ask the process to stop."""
        self._stopping.set()


def _nan0(value: float) -> float:
    return 0.0 if not math.isfinite(value) else value
