"""The simulator of ``sitl serve`` without sockets or clock: plant, hold, ESC, events, reset.

:class:`SimCore` owns the :class:`~sitl.plant.Plant` and the barometer
(:class:`~sitl.baro.Baro`) and answers, for the asyncio shell of :mod:`sitl.server`, the
messages of :mod:`sitl.hil_messages`.  The caller decides when a period is advanced
(lockstep or real time).  Models (``--model``, ``--test-stand``):

* ``quadrotor`` (default): eqs. (32)-(42), the motor commands as rotor speed commands;
* ``quadrotor`` on the test stand (``--test-stand``): the same with the translation locked
  (:class:`~sitl.plant.Plant` ``locked_translation``): the position and velocity stay at the
  start or reset values, the ground is never met;
* ``rigid-body``: eqs. (5)-(6), driven by the torque the commanded rotor speeds give through
  the mixer's forward map, eq. (42) (``speeds_from_commands``, then ``Gamma = N s^2``), with
  no motor lag and no gyroscopic couple; no translation.

On the test stand and for the rigid body the HIL_STATE_QUATERNION carries the fixed
position with zero velocity, and the accelerometer at rest, ``C(q) (-g e3)``.

* ``HIL_ACTUATOR_CONTROLS`` (:class:`~sitl.hil_messages.ActuatorCommand`): ``controls[0..3]``
  normalised motor commands in [0, 1] (rotor speed command ``u s_max``, NaN gives 0, see
  :meth:`airframe.mixer.QuadrotorGeometry.speeds_from_commands`); armed when
  ``mode & MAV_MODE_FLAG_SAFETY_ARMED``; ``time_usec`` the ``t_k`` of the sample answered.
  Motors are commanded 0 while disarmed, and 0 when no command came for
  :data:`~sitl.hil_messages.ESC_TIMEOUT_S` of simulated time (an ESC timeout).  In lockstep a
  command whose ``time_usec`` is not the current sample's is stale: counted and ignored.
* ``BA_DISTURBANCE`` (target system 0 or ours): at ``start_time_usec`` of simulated time (0:
  now), or (``time_base`` RELEASE) after the release, below: one sent before it waits and
  is scheduled as the release period starts (:class:`~sitl.disturbance.Schedule`); applied
  through :meth:`~sitl.plant.Plant.disturbance`; a start in the past applies for what is
  left.  Invalid ones are answered ``STATUSTEXT`` WARNING ``sim: disturbance rejected:
  <reason>``, valid ones INFO ``sim: disturbance at t=...`` (``at release + ...``: waiting).

Hold until armed (:class:`Hold`, ``--no-hold`` disables): the vehicle is held at its
initial state, time advancing, until the first armed command, and released at the start of
the period that command commands (``STATUSTEXT`` INFO ``sim: released at t=... s``).  While
held, the ``ATTITUDE_QUATERNION`` repeats one sample: the one a freshly seeded AHRS takes of
the initial state, which is sample 0 of :func:`sitl.simulation.simulate`.  At release the
AHRS is restarted and that sample drawn again, so that from release on the samples, and the
commands computed from them, are those of ``simulate(...)`` with the same seed, sample for
sample (shifted by the release time).  Without the hold the release is the first period
flown armed (no text, nothing restarted).

Barometer: ``HIL_SENSOR`` (:func:`~sitl.hil_messages.hil_sensor`) in the periods a sample
is due, sent before that period's other messages.  Its noise is a stream of its own,
``default_rng([seed, 1])``, restarted with the AHRS: while held the same hold sample
(sample 0 of a fresh stream) is sent when due, and at release the stream starts again.

Ground: :mod:`sitl.ground` after each period; ``STATUSTEXT`` WARNING
``sim: ground contact at V m/s`` on touchdown, INFO ``sim: lift-off``.

Reset and setup (``COMMAND_LONG`` ``MAV_CMD_BA_SIM_RESET`` and ``MAV_CMD_BA_SIM_SETUP``
for us, :meth:`SimCore.command_long`): :mod:`sitl.reset` and :mod:`sitl.sim_setup`; a
flight after a reset repeats a flight after a start.  ``MAV_CMD_INJECT_FAILURE``:
:mod:`sitl.failures` (cleared by a reset).  Other commands are answered UNSUPPORTED.
Rotor speeds: NAMED_VALUE_FLOAT ``ROT1_RAD_S``.. every :data:`ROTOR_REPORT_PERIODS` periods.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from airframe.capability import Capability
from airframe.vehicle import Vehicle
from mavlink_dialect import mavlink
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.statustext import statustext_messages
from sitl import baro as barometer
from sitl.ahrs import AhrsSample
from sitl.disturbance import ZERO3, Schedule
from sitl.failures import Failures
from sitl.ground import ContactEvent
from sitl.hil_messages import (
    RELEASE_TEXT,
    RESET_TEXT,
    ActuatorCommand,
    PeriodMessages,
    attitude_quaternion_fields,
    disturbance_from_message,
    hil_sensor_fields,
    hil_state_quaternion_fields,
    motor_commands,
    rotor_speed_payloads,
    specific_force_body,
)
from sitl.plant import Model, Plant
from sitl.reset import InitialState, reset_request
from sitl.sim_setup import SimSetup, setup_request

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]

#: The rotor speeds are reported every this many periods (76 / 8 = 9.5 Hz).
ROTOR_REPORT_PERIODS = 8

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
    model: Model = Model.QUADROTOR
    test_stand: bool = False
    """The quadrotor with its translation locked (an attitude test rig)."""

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
        if self.test_stand and self.model is not Model.QUADROTOR:
            raise ConfigError("--test-stand locks the quadrotor's translation; the rigid "
                              "body has none: give one of --test-stand, --model rigid-body")


class Hold:
    """Hold until armed: held until the first armed command, then released for good."""

    def __init__(self, enabled: bool = True) -> None:
        self.held = enabled
        self.released_at_s: float | None = None  # first period flown armed, held or not

    def start_period(self, armed: bool, t_s: float) -> bool:
        """Call at the start of each period with the armed bit in force; True on release."""
        if armed and self.released_at_s is None:
            self.held = False
            self.released_at_s = t_s
            return True
        return False


class SimCore:
    """The simulator without I/O: plant, barometer, hold, ground, disturbances, last command.

    :meth:`sample` and :meth:`sensor` give the messages of the current sample, and
    :meth:`messages` all of them in wire order (computed once per period, so sending them
    again draws no noise; :meth:`wire` the same packed once, what the server sends, and the
    pymavlink objects are only built when read); :meth:`actuator`, :meth:`disturbance` and
    :meth:`command_long` take received messages; :meth:`step` advances one period and
    returns event messages.
    """

    def __init__(self, vehicle: Vehicle, config: ServeConfig) -> None:
        self.vehicle = vehicle
        self.capability = Capability.of(vehicle)
        self._configure(config, 0)
        self.initial = InitialState(config.init_euler_deg, config.init_rates_deg_s,
                                    config.altitude_m)
        """The initial state in force: the serve options, or the last reset's."""
        self.pending_setup: SimSetup | None = None
        """A MAV_CMD_BA_SIM_SETUP stored for the next reset (:mod:`sitl.sim_setup`)."""
        self.baro = self._fresh_baro()
        self._hold_j = 0  # the current sample's period since the hold began
        self.hold = Hold(config.hold)
        self.command: ActuatorCommand | None = None
        self.schedule = Schedule()
        self.stale = 0
        self.rotor_speeds_rad_s: Vec4 = self.plant.rotor_speeds_rad_s
        self.end_k = (None if config.duration_s is None
                      else max(1, round(config.duration_s / self.plant.period_s)))
        self._hold_sample = self._first_sample() if self.hold.held else None
        self._hold_baro = self._first_baro() if self.hold.held else None
        self._sample = self._make_sample()

    def _configure(self, config: ServeConfig, k: int) -> None:
        """Plant, barometer and failures of ``config``'s options, at period ``k``."""
        vehicle = self.vehicle
        ahrs = vehicle.ahrs if config.rate_range_deg_s is None \
            else replace(vehicle.ahrs, rate_range_deg_s=config.rate_range_deg_s)
        self.config = config
        self.plant = Plant(vehicle, model=config.model, init_euler_deg=config.init_euler_deg,
                           init_rates_deg_s=config.init_rates_deg_s,
                           altitude_m=config.altitude_m, ahrs=ahrs, seed=config.seed,
                           noise=config.noise, locked_translation=config.test_stand)
        self.plant.k = k
        self.baro_params = vehicle.baro if config.noise else vehicle.baro.without_noise()
        self.failures = Failures(config.seed, tuple(  # type: ignore[arg-type]
            math.radians(r) for r in ahrs.rate_range_deg_s))

    @property
    def done(self) -> bool:
        """True once ``--duration`` of simulated time has been covered."""
        return self.end_k is not None and self.plant.k >= self.end_k

    def sample(self) -> tuple[Any, Any]:
        """``(HIL_STATE_QUATERNION, ATTITUDE_QUATERNION)`` of the current sample (None: no AHRS)."""
        _, hil, att = self._sample.objects()
        return hil, att

    def sensor(self) -> Any | None:
        """The current period's ``HIL_SENSOR`` (barometer), None when no sample is due."""
        return self._sample.objects()[0]

    def messages(self) -> tuple[Any, ...]:
        """What goes on the wire for the current period: HIL_SENSOR if due, then the sample."""
        return tuple(m for m in self._sample.objects() if m is not None)

    def wire(self) -> tuple[Any, ...]:
        """:meth:`messages` packed once (fast-codec payloads): the same frames, no objects."""
        return self._sample.wire

    def rotor_wire(self) -> tuple[Any, ...]:
        """The rotor speeds, what the server sends: four NAMED_VALUE_FLOAT packed once.

        Every :data:`ROTOR_REPORT_PERIODS` periods (:func:`sitl.hil_messages.rotor_speed_payloads`),
        () in the others.
        """
        p = self.plant
        return rotor_speed_payloads(p.t_us, self.rotor_speeds_rad_s) \
            if p.k % ROTOR_REPORT_PERIODS == 0 else ()

    @property
    def awaits_answer(self) -> bool:
        """False when this period sent no AHRS sample (a failure): no command answers it."""
        return self._sample.attitude_fields is not None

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
        when = self.schedule.add(d, self.hold.released_at_s)
        return statustext_messages(_INFO, f"sim: disturbance {when}")

    def command_long(self, msg: Any) -> list[Any]:
        """Take a ``COMMAND_LONG``; returns the answer (none if it is not for us).

        ``MAV_CMD_BA_SIM_RESET`` is applied (see the module docstring), a
        ``MAV_CMD_BA_SIM_SETUP`` stored for the next reset (:mod:`sitl.sim_setup`); the
        answer is ``COMMAND_ACK`` and ``STATUSTEXT``, addressed to the sender.
        """
        if msg.target_system not in (0, self.config.system_id) or \
                msg.target_component not in (0, SIM_COMPONENT_ID):
            return []
        if msg.command == mavlink.MAV_CMD_INJECT_FAILURE:
            result, text = self.failures.command((msg.param1, msg.param2, msg.param3))
            return [_ack(msg, result), *statustext_messages(_WARNING, text)]
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        if msg.command == mavlink.MAV_CMD_BA_SIM_SETUP:
            setup = setup_request(params, self.pending_setup or SimSetup.of(self.config),
                                  self.config.model, self.vehicle.ahrs.rate_range_deg_s)
            if isinstance(setup, str):
                return [_ack(msg, mavlink.MAV_RESULT_DENIED),
                        *statustext_messages(_WARNING, f"sim: setup rejected: {setup}")]
            self.pending_setup = setup
            return [_ack(msg, mavlink.MAV_RESULT_ACCEPTED), *statustext_messages(
                _INFO, f"sim: setup for the next reset: {setup.describe()}")]
        if msg.command != mavlink.MAV_CMD_BA_SIM_RESET:
            return [_ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)]
        request = reset_request(params, self.initial)
        if isinstance(request, str):
            return [_ack(msg, mavlink.MAV_RESULT_DENIED),
                    *statustext_messages(_WARNING, f"sim: reset rejected: {request}")]
        self.reset(request)
        return [_ack(msg, mavlink.MAV_RESULT_ACCEPTED), *statustext_messages(
            _INFO, RESET_TEXT.format(t=self.plant.t_s, state=request.describe()))]

    def reset(self, state: InitialState) -> None:
        """Put the vehicle in ``state`` one period later, as at a start (module docstring)."""
        if self.pending_setup is not None:  # a fresh plant, barometer and failures
            self._configure(self.pending_setup.config(self.config), self.plant.k)
            self.pending_setup = None
        p = self.plant
        p.k += 1  # time keeps running forward; nothing is integrated
        p.reset(state.euler_deg, state.rates_deg_s, state.altitude_m)
        self.initial = state
        self.schedule.clear()
        self.command = None
        self.failures.clear()
        self.rotor_speeds_rad_s = p.rotor_speeds_rad_s
        self.hold = Hold(self.config.hold)
        self._hold_j = 0
        self.baro = self._fresh_baro()
        if self.hold.held:
            self._hold_sample = self._first_sample()
            self._hold_baro = self._first_baro()
        else:
            p.restart_ahrs()
        self._sample = self._make_sample()

    def step(self) -> list[Any]:
        """Advance one period with the command in force; returns STATUSTEXT events."""
        p = self.plant
        t = p.t_s
        events: list[Any] = []
        cmd = self.command
        armed = cmd is not None and cmd.armed and cmd.live(t)
        held = self.hold.held
        if self.hold.start_period(armed, t):
            if held:
                p.restart_ahrs()
                p.sample()  # the sample at release: the hold sample, now drawn from the AHRS
                self.baro = self._fresh_baro()
                self.baro.step(self._height_m())  # and the barometer's, the hold one
                events.extend(statustext_messages(_INFO, RELEASE_TEXT.format(t=t)))
            for when in self.schedule.release(t):  # felt from this period on
                events.extend(statustext_messages(_INFO, f"sim: disturbance {when}"))
        if self.hold.held:
            p.k += 1  # held by hand: time goes on, the state does not
            self._hold_j += 1
        else:
            torque, force = p.disturbance(self.schedule.active)
            speeds = self.vehicle.geometry.speeds_from_commands(
                self.failures.motors(motor_commands(cmd, t)))
            self.rotor_speeds_rad_s = speeds  # the rigid body's: no motor lag
            if p.quadrotor:
                p.advance(speeds, torque, force)
                self.rotor_speeds_rad_s = p.rotor_speeds_rad_s
            else:  # the rigid body: the rotors' torque of eq. (42), no motor lag
                g1, g2, g3, _ = self.vehicle.geometry.mix(
                    (speeds[0] ** 2, speeds[1] ** 2, speeds[2] ** 2, speeds[3] ** 2))
                p.advance((g1, g2, g3), torque)
            c = p.apply_ground()  # None for the rigid body
            event = ContactEvent.NONE if c is None else c.event
            if event is ContactEvent.TOUCHDOWN:
                assert c is not None
                events.extend(statustext_messages(
                    _WARNING, f"sim: ground contact at {c.impact_speed_m_s:.2f} m/s"))
            elif event is ContactEvent.LIFTOFF:
                events.extend(statustext_messages(_INFO, "sim: lift-off"))
        now = p.t_s
        self.schedule.expire(now)
        self._sample = self._make_sample()
        return events

    def _first_sample(self) -> AhrsSample:
        """Sample 0 of a freshly seeded AHRS, leaving the AHRS freshly seeded."""
        p = self.plant
        p.restart_ahrs()
        s = p.sample()
        p.restart_ahrs()
        return s

    def _fresh_baro(self) -> barometer.Baro:
        """The barometer with its noise stream at the start: ``default_rng([seed, 1])``."""
        return barometer.Baro(self.baro_params, np.random.default_rng([self.config.seed, 1]),
                              self.vehicle.ahrs.rate_hz)

    def _first_baro(self) -> barometer.BaroSample:
        """Sample 0 of a fresh barometer at the current height (the barometer is left fresh)."""
        s = self._fresh_baro().step(self._height_m())
        assert s is not None  # sample 0 is always due
        return s

    def _position_m(self) -> Vec3:
        p = self.plant
        return p.position_m if p.quadrotor else p.fixed_position_m

    def _height_m(self) -> float:
        return -self._position_m()[2]

    def _make_sample(self) -> PeriodMessages:
        p = self.plant
        held = self.hold.held
        quadrotor, locked = p.quadrotor, p.locked_translation
        resting = held or p.ground.rest is not None or locked or not quadrotor
        hold_sample = self._hold_sample
        ahrs = self.failures.ahrs(
            hold_sample if held and hold_sample is not None else p.sample())
        position = p.position_m if quadrotor else p.fixed_position_m  # _position_m()
        if held and self._hold_baro is not None:
            rate = self.baro_params.rate_hz
            due = barometer.due(self._hold_j, rate, self.vehicle.ahrs.rate_hz)
            baro = self._hold_baro if due else None
        else:
            baro = self.baro.step(-position[2])  # _height_m()
        baro = self.failures.baro(baro)
        q = p.q
        if resting:  # the accelerometer at rest: no thrust, no disturbance force
            f = specific_force_body(q, 0.0, ZERO3, mass_kg=self.vehicle.mass_kg,
                                    gravity_m_s2=self.vehicle.gravity_m_s2, resting=True)
        else:
            force_n = p.disturbance(self.schedule.active)[1]
            f = specific_force_body(q, p.rotor_wrench()[3], force_n, mass_kg=self.vehicle.mass_kg,
                                    gravity_m_s2=self.vehicle.gravity_m_s2, resting=False)
        velocity = ZERO3 if locked else p.velocity_m_s
        t_us = p.t_us
        return PeriodMessages(
            None if baro is None else hil_sensor_fields(t_us, baro),
            hil_state_quaternion_fields(t_us=t_us, q=q, omega_rad_s=p.omega_rad_s,
                                        position_m=position, velocity_m_s=velocity,
                                        specific_force_m_s2=f),
            None if ahrs is None else attitude_quaternion_fields(t_us, ahrs))


def _ack(msg: Any, result: int) -> Any:
    """``COMMAND_ACK`` of ``msg`` with ``result``, addressed to its sender."""
    return mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                               msg.get_srcComponent())
