"""``sitl serve``: the simulated quadrotor as a MAVLink HIL peer over TCP, as PX4's SITL does.

The autopilot connects to ``tcp:HOST:PORT`` (default 127.0.0.1:4560); one connection at a
time, a new one replaces the old.  We send as system ``--system-id``, component
:data:`SIM_COMPONENT_ID` (25, ``MAV_COMP_ID_USER1``).

Each control period ``k`` (``T = vehicle.control_period_s``, 1/76 s; sample time
``t_k = plant.t_us`` us) one write carries

* ``HIL_STATE_QUATERNION``, ground truth: ``time_usec = t_k``, attitude, body rates (rad/s),
  lat/lon (degE7) of the NED position around PX4's default home (47.397742 N, 8.545594 E,
  PX4's azimuthal equidistant projection), ``alt = 488000 mm + altitude above ground``,
  NED velocity (cm/s), ``ind/true_airspeed`` = horizontal speed (cm/s), and ``x/y/zacc`` the
  specific force in body FRD axes (mG, 1 g = 9.80665 m/s^2): ``(F_ext_b - T e3) / m`` in the
  air, ``C(q) (-g e3)`` (-1000 mG on z when level) while the vehicle is held or on the ground;
* ``ATTITUDE_QUATERNION``, the AHRS sample of :meth:`sitl.plant.Plant.sample`:
  ``time_boot_ms = t_k // 1000``, q, body rates (rad/s), ``repr_offset_q`` zero.

It receives

* ``HIL_ACTUATOR_CONTROLS``: ``controls[0..3]`` normalised motor commands in [0, 1]
  (rotor speed command ``u s_max``, NaN gives 0, see
  :meth:`airframe.mixer.QuadrotorGeometry.speeds_from_commands`); armed when
  ``mode & MAV_MODE_FLAG_SAFETY_ARMED``; ``time_usec`` the ``t_k`` of the sample answered.
  Motors are commanded 0 while disarmed, and 0 when no command came for
  :data:`ESC_TIMEOUT_S` of simulated time (an ESC timeout);
* ``BA_DISTURBANCE`` (target system 0 or ours): scheduled at ``start_time_usec`` of simulated
  time (0: now) and applied through :meth:`~sitl.plant.Plant.disturbance`; a start in the past
  applies for what is left.  Invalid ones are answered ``STATUSTEXT`` WARNING
  ``sim: disturbance rejected: <reason>``, valid ones INFO ``sim: disturbance at ...``.

Timing.  ``--lockstep``: after sample ``k`` the simulator waits (forever) for the
``HIL_ACTUATOR_CONTROLS`` with ``time_usec == t_k`` (others are counted stale and ignored),
advances one period with it and sends sample ``k + 1``; on a new connection sample ``k`` is
sent again.  Real time: the clock starts at the first connection; deadline
``start + n T / speed`` (``time.monotonic()``, no drift); each tick advances one period with the
latest command (zero-order hold) and sends the sample.  When late, the due periods are run
back to back, at most :data:`MAX_BURST` per wake-up; beyond that the clock is re-anchored
and the periods skipped are counted as slipped (simulated time then lags wall time).  The
simulation keeps running in real time while no autopilot is connected.

Hold until armed (``--no-hold`` disables): the vehicle is held at its initial state, time
advancing, until the first armed command, and released at the start of the period that
command commands (``STATUSTEXT`` INFO ``sim: released at t=... s``).  While held, the
``ATTITUDE_QUATERNION`` repeats one sample: the one a freshly seeded AHRS takes of the
initial state, which is sample 0 of :func:`sitl.simulation.simulate`.  At release the AHRS
is restarted and that sample drawn again, so that from release on the samples, and the
commands computed from them, are those of ``simulate(...)`` with the same seed, sample for
sample (shifted by the release time).

Ground: :mod:`sitl.ground` after each period; ``STATUSTEXT`` WARNING
``sim: ground contact at V m/s`` on touchdown, INFO ``sim: lift-off``.

Only the quadrotor is served: the rigid-body model has no motors for
``HIL_ACTUATOR_CONTROLS`` to command.

Structure: pure functions build and read messages; :class:`Hold` and :class:`SimCore` hold
the state machine and the plant with no clock and no I/O; :class:`Server` only wires the
socket, the timer and the signals to them.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, TextIO

from airframe.vehicle import Vehicle
from autopilot.quaternion import ned_to_body
from mavlink_dialect import mavlink
from mavlink_dialect.constants import HOME_ALT_MM, HOME_LAT_DEG, HOME_LON_DEG, SIM_COMPONENT_ID
from mavlink_dialect.links import Address, TcpLink, run
from mavlink_dialect.statustext import statustext_messages
from sitl.ahrs import AhrsSample
from sitl.disturbance import ZERO3, Disturbance, Frame
from sitl.ground import ContactEvent
from sitl.plant import Model, Plant

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]

#: Earth radius of PX4's map projection (m).
EARTH_RADIUS_M = 6_371_000.0
#: 1 g for the mG unit of HIL_STATE_QUATERNION (m/s^2).
STANDARD_GRAVITY_M_S2 = 9.80665
#: Motor commands drop to 0 after this much simulated time without a command (s).
ESC_TIMEOUT_S = 0.5
#: Real time: most periods run back to back on one late wake-up.
MAX_BURST = 4
#: Real time: a sample is dropped while this much is still unsent to the peer (bytes).
WRITE_BUFFER_LIMIT_B = 1 << 20
#: Longest STATUSTEXT text (characters).

_ZERO4: Vec4 = (0.0, 0.0, 0.0, 0.0)
_INT16 = (-32768, 32767)
_UINT16 = (0, 65535)
_INT32 = (-(2**31), 2**31 - 1)


class ConfigError(ValueError):
    """Serve options that cannot be used."""


@dataclass(frozen=True, slots=True)
class ServeConfig:
    """Options of ``sitl serve`` (see the command-line help; SI units, angles in degrees)."""

    host: str = "127.0.0.1"
    port: int = 4560
    lockstep: bool = False
    speed: float = 1.0
    seed: int = 0
    noise: bool = True
    init_euler_deg: Vec3 = (0.0, 0.0, 0.0)
    init_rates_deg_s: Vec3 = (0.0, 0.0, 0.0)
    altitude_m: float = 10.0
    system_id: int = 1
    rate_range_deg_s: Vec3 | None = None
    hold: bool = True
    duration_s: float | None = None
    spin_s: float = 0.002
    """Real time: the last part of each period (s) waited for by spinning on the clock."""

    def __post_init__(self) -> None:
        """Reject values out of range with a one-line reason."""
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"--port must be 0..65535, got {self.port}")
        if not 1 <= self.system_id <= 255:
            raise ConfigError(f"--system-id must be 1..255, got {self.system_id}")
        if not (math.isfinite(self.speed) and self.speed > 0.0):
            raise ConfigError(f"--speed must be > 0, got {self.speed}")
        if not (math.isfinite(self.altitude_m) and self.altitude_m >= 0.0):
            raise ConfigError(f"--altitude-m must be >= 0, got {self.altitude_m}")
        if self.rate_range_deg_s is not None and not min(self.rate_range_deg_s) > 0.0:
            raise ConfigError(f"--rate-range-deg-s must be > 0, got {self.rate_range_deg_s}")
        if self.duration_s is not None and not self.duration_s > 0.0:
            raise ConfigError(f"--duration must be > 0, got {self.duration_s}")


# --- messages: pure functions ------------------------------------------------------------


def clamp_int(value: float, bounds: tuple[int, int]) -> int:
    """``value`` rounded and clipped to an integer field's range; NaN gives 0."""
    if math.isnan(value):
        return 0
    lo, hi = bounds
    if value <= lo:
        return lo
    if value >= hi:
        return hi
    return round(value)


def ned_to_geodetic(
    north_m: float, east_m: float, *, lat0_deg: float = HOME_LAT_DEG,
    lon0_deg: float = HOME_LON_DEG,
) -> tuple[float, float]:
    """Latitude, longitude (deg) of a horizontal NED offset (m) from the home position.

    Inverse azimuthal equidistant projection, as PX4's ``MapProjection::reproject``.
    """
    lat0, lon0 = math.radians(lat0_deg), math.radians(lon0_deg)
    x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0 or not math.isfinite(c):
        return lat0_deg, lon0_deg
    sin_c, cos_c = math.sin(c), math.cos(c)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    lat = math.asin(cos_c * sin_lat0 + x * sin_c * cos_lat0 / c)
    lon = lon0 + math.atan2(y * sin_c, c * cos_lat0 * cos_c - x * sin_lat0 * sin_c)
    return math.degrees(lat), math.degrees(lon)


def specific_force_body(
    q: Sequence[float], thrust_n: float, force_ext_ned_n: Vec3, *, mass_kg: float,
    gravity_m_s2: float, resting: bool,
) -> Vec3:
    """What an accelerometer reads (m/s^2, body FRD): acceleration minus gravity.

    In the air ``(C(q) F_ext - T e3) / m``; at rest (held, on the ground) ``C(q) (-g e3)``.
    """
    q0, q1, q2, q3 = q
    if resting:
        # Third column of C(q) times -g.
        g = -gravity_m_s2
        return (2.0 * (q1 * q3 - q0 * q2) * g, 2.0 * (q2 * q3 + q0 * q1) * g,
                (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * g)
    fx, fy, fz = ned_to_body(q, force_ext_ned_n)
    inv_m = 1.0 / mass_kg
    return (fx * inv_m, fy * inv_m, (fz - thrust_n) * inv_m)


def hil_state_quaternion(
    *, t_us: int, q: Sequence[float], omega_rad_s: Sequence[float], position_m: Vec3,
    velocity_m_s: Vec3, specific_force_m_s2: Vec3,
) -> Any:
    """``HIL_STATE_QUATERNION`` of the true state (see the module docstring for the units)."""
    north, east, down = position_m
    lat, lon = ned_to_geodetic(north, east)
    vx, vy, vz = velocity_m_s
    w1, w2, w3 = omega_rad_s
    ax, ay, az = (a * 1000.0 / STANDARD_GRAVITY_M_S2 for a in specific_force_m_s2)
    airspeed = clamp_int(100.0 * math.hypot(vx, vy), _UINT16)
    return mavlink.MAVLink_hil_state_quaternion_message(
        t_us, [float(c) for c in q], w1, w2, w3,
        clamp_int(lat * 1e7, _INT32), clamp_int(lon * 1e7, _INT32),
        clamp_int(HOME_ALT_MM - 1000.0 * down, _INT32),
        clamp_int(100.0 * vx, _INT16), clamp_int(100.0 * vy, _INT16),
        clamp_int(100.0 * vz, _INT16), airspeed, airspeed,
        clamp_int(ax, _INT16), clamp_int(ay, _INT16), clamp_int(az, _INT16),
    )


def attitude_quaternion(t_us: int, sample: AhrsSample) -> Any:
    """``ATTITUDE_QUATERNION`` of one AHRS sample taken at ``t_us``."""
    q0, q1, q2, q3 = sample.q
    w1, w2, w3 = sample.omega_rad_s
    return mavlink.MAVLink_attitude_quaternion_message(
        (t_us // 1000) % 2**32, q0, q1, q2, q3, w1, w2, w3, [0.0, 0.0, 0.0, 0.0])


def statustext(severity: int, text: str) -> list[Any]:
    """``STATUSTEXT`` (MAV_SEVERITY ``severity``), in MAVLink 2 chunks beyond 50 bytes."""
    return statustext_messages(severity, text)


def disturbance_from_message(msg: Any, now_s: float) -> Disturbance | str:
    """The :class:`~sitl.disturbance.Disturbance` a ``BA_DISTURBANCE`` asks for, or why not.

    ``start_time_usec = 0`` means ``now_s`` (s).
    """
    torque = tuple(float(v) for v in msg.torque_nm)
    force = tuple(float(v) for v in msg.force_n)
    duration = float(msg.duration_s)
    if not all(math.isfinite(v) for v in (duration, *torque, *force)):
        return "non-finite value"
    if duration < 0.0:
        return f"duration {duration:g} s < 0"
    if msg.frame not in (Frame.BODY, Frame.WORLD):
        return f"unknown frame {msg.frame}"
    start = msg.start_time_usec / 1e6 if msg.start_time_usec else now_s
    return Disturbance(start_s=start, duration_s=duration, torque_nm=torque,  # type: ignore[arg-type]
                       force_n=force, frame=Frame(msg.frame))  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class ActuatorCommand:
    """The latest ``HIL_ACTUATOR_CONTROLS``: motor commands in [0, 1], armed, when received (s)."""

    motors: Vec4
    armed: bool
    received_s: float

    @classmethod
    def from_message(cls, msg: Any, received_s: float) -> ActuatorCommand:
        """Read ``controls[0..3]`` and the armed bit of ``mode``."""
        c = msg.controls
        armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        return cls((float(c[0]), float(c[1]), float(c[2]), float(c[3])), armed, received_s)

    def live(self, t_s: float) -> bool:
        """True while the command is younger than :data:`ESC_TIMEOUT_S` at ``t_s``."""
        return t_s - self.received_s < ESC_TIMEOUT_S


def motor_commands(command: ActuatorCommand | None, t_s: float) -> Vec4:
    """Normalised motor commands in force at ``t_s``: 0 when none, disarmed or timed out."""
    if command is None or not command.armed or not command.live(t_s):
        return _ZERO4
    return command.motors


# --- state machine and plant: no clock, no I/O -------------------------------------------


class Hold:
    """Hold until armed: held until the first armed command, then released for good."""

    def __init__(self, enabled: bool = True) -> None:
        self.held = enabled
        self.released_at_s: float | None = None if enabled else 0.0

    def start_period(self, armed: bool, t_s: float) -> bool:
        """Call at the start of each period with the armed bit in force; True on release."""
        if self.held and armed:
            self.held = False
            self.released_at_s = t_s
            return True
        return False


class SimCore:
    """The simulator without I/O: plant, hold, ground, disturbances, latest command.

    :meth:`sample` gives the messages of the current sample (computed once per period, so
    sending it again does not draw AHRS noise); :meth:`actuator` and :meth:`disturbance`
    take received messages; :meth:`step` advances one period and returns event messages.
    """

    def __init__(self, vehicle: Vehicle, config: ServeConfig) -> None:
        ahrs = vehicle.ahrs
        if config.rate_range_deg_s is not None:
            ahrs = replace(ahrs, rate_range_deg_s=config.rate_range_deg_s)
        self.config = config
        self.vehicle = vehicle
        self.plant = Plant(vehicle, model=Model.QUADROTOR, init_euler_deg=config.init_euler_deg,
                           init_rates_deg_s=config.init_rates_deg_s,
                           altitude_m=config.altitude_m, ahrs=ahrs, seed=config.seed,
                           noise=config.noise)
        self.hold = Hold(config.hold)
        self.command: ActuatorCommand | None = None
        self.disturbances: list[Disturbance] = []
        self.stale = 0
        self.end_k = (None if config.duration_s is None
                      else max(1, round(config.duration_s / self.plant.period_s)))
        self._hold_sample = self._first_sample() if self.hold.held else None
        self._sample = self._make_sample()

    @property
    def done(self) -> bool:
        """True once ``--duration`` of simulated time has been covered."""
        return self.end_k is not None and self.plant.k >= self.end_k

    def sample(self) -> tuple[Any, Any]:
        """``(HIL_STATE_QUATERNION, ATTITUDE_QUATERNION)`` of the current sample."""
        return self._sample

    def answers(self, msg: Any) -> bool:
        """True when an ``HIL_ACTUATOR_CONTROLS`` answers the current sample."""
        return msg.time_usec == self.plant.t_us

    def actuator(self, msg: Any, *, lockstep: bool) -> bool:
        """Take an ``HIL_ACTUATOR_CONTROLS``; True when it answers the current sample.

        In lockstep a message that does not answer it is stale: counted and ignored.
        """
        answers = self.answers(msg)
        if lockstep and not answers:
            self.stale += 1
            return False
        self.command = ActuatorCommand.from_message(msg, self.plant.t_s)
        return answers

    def disturbance(self, msg: Any) -> list[Any]:
        """Take a ``BA_DISTURBANCE``; returns the STATUSTEXT answer (none if not for us)."""
        if msg.target_system not in (0, self.config.system_id):
            return []
        d = disturbance_from_message(msg, self.plant.t_s)
        if isinstance(d, str):
            return statustext(mavlink.MAV_SEVERITY_WARNING, f"sim: disturbance rejected: {d}")
        self.disturbances.append(d)
        return statustext(mavlink.MAV_SEVERITY_INFO,
                           f"sim: disturbance at t={d.start_s:.3f} s for {d.duration_s:.3f} s")

    def step(self) -> list[Any]:
        """Advance one period with the command in force; returns STATUSTEXT events."""
        p = self.plant
        t = p.t_s
        events: list[Any] = []
        cmd = self.command
        armed = cmd is not None and cmd.armed and cmd.live(t)
        if self.hold.start_period(armed, t):
            p.restart_ahrs()
            p.sample()  # the sample at release: the hold sample, now drawn from the AHRS
            events.extend(statustext(mavlink.MAV_SEVERITY_INFO, f"sim: released at t={t:.3f} s"))
        if self.hold.held:
            p.k += 1  # held by hand: time goes on, the state does not
        else:
            torque, force = p.disturbance(self.disturbances)
            p.advance(self.vehicle.geometry.speeds_from_commands(motor_commands(cmd, t)),
                      torque, force)
            c = p.apply_ground()
            assert c is not None  # serve flies the quadrotor only
            if c.event is ContactEvent.TOUCHDOWN:
                events.extend(statustext(mavlink.MAV_SEVERITY_WARNING,
                                         f"sim: ground contact at {c.impact_speed_m_s:.2f} m/s"))
            elif c.event is ContactEvent.LIFTOFF:
                events.extend(statustext(mavlink.MAV_SEVERITY_INFO, "sim: lift-off"))
        now = p.t_s
        self.disturbances = [d for d in self.disturbances if now < d.start_s + d.duration_s]
        self._sample = self._make_sample()
        return events

    def _first_sample(self) -> AhrsSample:
        """Sample 0 of a freshly seeded AHRS, leaving the AHRS freshly seeded."""
        p = self.plant
        p.restart_ahrs()
        s = p.sample()
        p.restart_ahrs()
        return s

    def _make_sample(self) -> tuple[Any, Any]:
        p = self.plant
        held = self.hold.held
        resting = held or self.plant.ground.on_ground
        ahrs = self._hold_sample if held and self._hold_sample is not None else p.sample()
        force = ZERO3 if resting else p.disturbance(self.disturbances)[1]
        f = specific_force_body(p.q, p.rotor_wrench()[3], force, mass_kg=self.vehicle.mass_kg,
                                gravity_m_s2=self.vehicle.gravity_m_s2, resting=resting)
        hil = hil_state_quaternion(t_us=p.t_us, q=p.q, omega_rad_s=p.omega_rad_s,
                                   position_m=p.position_m, velocity_m_s=p.velocity_m_s,
                                   specific_force_m_s2=f)
        return hil, attitude_quaternion(p.t_us, ahrs)


# --- asyncio shell -----------------------------------------------------------------------



class Server:
    """Wires a TCP listener, the real-time timer and SIGINT/SIGTERM to a :class:`SimCore`."""

    def __init__(self, core: SimCore, config: ServeConfig, *, log: TextIO = sys.stderr) -> None:
        self.core = core
        self.config = config
        self.log = log
        self.link: TcpLink | None = None
        self.connections = 0
        self.dropped = 0
        self.late_ticks = 0
        self.slipped = 0
        self._stop: asyncio.Event | None = None
        self._connected: asyncio.Event | None = None
        self.exit_code = 0

    async def run(self) -> int:
        """Listen, serve until a signal or ``--duration``, close; returns the exit code."""
        loop = asyncio.get_running_loop()
        self._stop, self._connected = asyncio.Event(), asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._stop.set)
        server = await loop.create_server(self._make_link, self.config.host, self.config.port)
        host, port = server.sockets[0].getsockname()[:2]
        print(f"sitl serve: listening on tcp:{host}:{port}", flush=True)
        ticker = None if self.config.lockstep else asyncio.create_task(self._realtime())
        try:
            await self._stop.wait()
        finally:
            server.close()
            if ticker is not None:
                ticker.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await ticker
            link = self.link
            if link is not None:
                link.close()  # sends what is buffered first
                try:
                    await asyncio.wait_for(link.wait_closed(), 1.0)
                except TimeoutError:
                    link.abort()
            await server.wait_closed()
        c, p = self.core, self.core.plant
        print(f"sitl serve: stopped at t={p.t_s:.3f} s after {p.k} periods: "
              f"{self.connections} connections, {c.stale} stale commands, "
              f"{self.late_ticks} late ticks, {self.slipped} periods slipped, "
              f"{self.dropped} samples dropped", file=self.log, flush=True)
        return self.exit_code

    def _make_link(self) -> TcpLink:
        return TcpLink("autopilot", self.config.system_id, SIM_COMPONENT_ID,
                       self._on_link_message, self._on_link_closed, self._on_link_open)

    def _on_link_open(self, link: TcpLink) -> None:
        old, self.link = self.link, link
        if old is not None:
            old.abort()
        self.connections += 1
        assert self._connected is not None
        self._connected.set()
        self._send(link, [], self.core.sample())

    def _on_link_message(self, msg: Any, link: TcpLink, peer: Address | None) -> None:
        if link is self.link:
            self._on_message(link, msg)

    def _on_link_closed(self, link: TcpLink) -> None:
        if self.link is link:
            self.link = None

    def _on_message(self, link: TcpLink, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            if self.core.actuator(msg, lockstep=self.config.lockstep) and self.config.lockstep:
                self._step()
        elif kind == "BA_DISTURBANCE":
            self._send(link, self.core.disturbance(msg), ())

    def _step(self) -> None:
        if self.core.done:
            return
        events = self.core.step()
        self._send(self.link, events, self.core.sample())
        if self.core.done and self._stop is not None:
            self._stop.set()

    def _send(self, link: TcpLink | None, events: Sequence[Any], sample: Sequence[Any]) -> None:
        """One write of the events and the sample; dropped when the peer does not read."""
        if link is None or not link.connected:
            return
        if link.write_buffer_size > WRITE_BUFFER_LIMIT_B:
            self.dropped += 1
            return
        link.send_bytes(b"".join(link.encode(m) for m in (*events, *sample)))

    async def _realtime(self) -> None:
        """Absolute-deadline ticks from the first connection (see the module docstring)."""
        assert self._connected is not None and self._stop is not None
        await self._connected.wait()
        try:
            await self._tick()
        except Exception as exc:  # noqa: BLE001 - reported, then a clean shutdown
            print(f"sitl serve: simulation stopped: {exc!r}", file=self.log)
            self.exit_code = 1
            self._stop.set()

    async def _tick(self) -> None:
        period = self.core.plant.period_s / self.config.speed
        spin = self.config.spin_s
        start, n = time.monotonic(), 0
        while not self.core.done:
            deadline = start + (n + 1) * period
            delay = deadline - time.monotonic()
            if delay > spin:
                # Event-loop timers have a resolution of about a millisecond: sleep until
                # just before the deadline, then spin on the clock for the rest.
                await asyncio.sleep(delay - spin)
            while time.monotonic() < deadline:
                pass
            due = max(1, int((time.monotonic() - start) / period) - n)
            if due > 1:
                self.late_ticks += 1
            if due > MAX_BURST:
                self.slipped += due - MAX_BURST
                start += (due - MAX_BURST) * period
                due = MAX_BURST
            for _ in range(due):
                self._step()
                n += 1
                if self.core.done:
                    return


def serve(config: ServeConfig, vehicle: Vehicle) -> int:
    """Run the simulator process until SIGINT, SIGTERM or ``--duration``; returns the exit code.

    0 on a signal or at the end of ``--duration``, 1 when the simulation itself failed.
    """
    server = Server(SimCore(vehicle, config), config)
    try:
        return run(server.run())
    except KeyboardInterrupt:
        return 0
