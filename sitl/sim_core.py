"""The simulator of ``sitl serve`` without sockets or clock: plant, hold, ESC, events.

:class:`SimCore` owns the :class:`~sitl.plant.Plant` (quadrotor only: the rigid-body model
has no motors for ``HIL_ACTUATOR_CONTROLS`` to command) and answers, for the asyncio shell
of :mod:`sitl.server`, the messages of :mod:`sitl.hil_messages`.  The caller decides when a
period is advanced (lockstep or real time).

* ``HIL_ACTUATOR_CONTROLS`` (:class:`ActuatorCommand`): ``controls[0..3]`` normalised motor
  commands in [0, 1] (rotor speed command ``u s_max``, NaN gives 0, see
  :meth:`airframe.mixer.QuadrotorGeometry.speeds_from_commands`); armed when
  ``mode & MAV_MODE_FLAG_SAFETY_ARMED``; ``time_usec`` the ``t_k`` of the sample answered.
  Motors are commanded 0 while disarmed, and 0 when no command came for
  :data:`ESC_TIMEOUT_S` of simulated time (an ESC timeout).  In lockstep a command whose
  ``time_usec`` is not the current sample's is stale: counted and ignored.
* ``BA_DISTURBANCE`` (target system 0 or ours): scheduled at ``start_time_usec`` of simulated
  time (0: now) and applied through :meth:`~sitl.plant.Plant.disturbance`; a start in the past
  applies for what is left.  Invalid ones are answered ``STATUSTEXT`` WARNING
  ``sim: disturbance rejected: <reason>``, valid ones INFO ``sim: disturbance at ...``.

Hold until armed (:class:`Hold`, ``--no-hold`` disables): the vehicle is held at its
initial state, time advancing, until the first armed command, and released at the start of
the period that command commands (``STATUSTEXT`` INFO ``sim: released at t=... s``).  While
held, the ``ATTITUDE_QUATERNION`` repeats one sample: the one a freshly seeded AHRS takes of
the initial state, which is sample 0 of :func:`sitl.simulation.simulate`.  At release the
AHRS is restarted and that sample drawn again, so that from release on the samples, and the
commands computed from them, are those of ``simulate(...)`` with the same seed, sample for
sample (shifted by the release time).

Ground: :mod:`sitl.ground` after each period; ``STATUSTEXT`` WARNING
``sim: ground contact at V m/s`` on touchdown, INFO ``sim: lift-off``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from airframe.capability import Capability
from airframe.vehicle import Vehicle
from mavlink_dialect import mavlink
from mavlink_dialect.statustext import statustext_messages
from sitl.ahrs import AhrsSample
from sitl.disturbance import ZERO3, Disturbance
from sitl.ground import ContactEvent
from sitl.hil_messages import (
    attitude_quaternion,
    disturbance_from_message,
    hil_state_quaternion,
    specific_force_body,
)
from sitl.plant import Model, Plant

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]

#: Motor commands drop to 0 after this much simulated time without a command (s).
ESC_TIMEOUT_S = 0.5

_ZERO4: Vec4 = (0.0, 0.0, 0.0, 0.0)
_INFO = mavlink.MAV_SEVERITY_INFO
_WARNING = mavlink.MAV_SEVERITY_WARNING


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
    takeover: bool = False
    """A new connection replaces the current autopilot's (default: it is refused)."""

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
        self.capability = Capability.of(vehicle)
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
        d = disturbance_from_message(msg, self.plant.t_s, self.capability)
        if isinstance(d, str):
            return statustext_messages(_WARNING, f"sim: disturbance rejected: {d}")
        self.disturbances.append(d)
        return statustext_messages(
            _INFO, f"sim: disturbance at t={d.start_s:.3f} s for {d.duration_s:.3f} s")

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
            events.extend(statustext_messages(_INFO, f"sim: released at t={t:.3f} s"))
        if self.hold.held:
            p.k += 1  # held by hand: time goes on, the state does not
        else:
            torque, force = p.disturbance(self.disturbances)
            p.advance(self.vehicle.geometry.speeds_from_commands(motor_commands(cmd, t)),
                      torque, force)
            c = p.apply_ground()
            assert c is not None  # serve flies the quadrotor only
            if c.event is ContactEvent.TOUCHDOWN:
                events.extend(statustext_messages(
                    _WARNING, f"sim: ground contact at {c.impact_speed_m_s:.2f} m/s"))
            elif c.event is ContactEvent.LIFTOFF:
                events.extend(statustext_messages(_INFO, "sim: lift-off"))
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
