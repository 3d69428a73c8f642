"""Failure injection in the simulator: ``MAV_CMD_INJECT_FAILURE`` (420), as PX4's simulators.

PX4 (``failure <unit> <type> -i N``, MAVSDK's Failure plugin) sends ``COMMAND_LONG``
``MAV_CMD_INJECT_FAILURE`` with param1 the ``FAILURE_UNIT``, param2 the ``FAILURE_TYPE``,
param3 the instance (0: all instances, else 1..N); the simulator carries the failure out.
Pure: no I/O, no clock; :class:`sitl.sim_core.SimCore` applies :class:`Failures` once per
period to the motor commands, the AHRS sample and the barometer sample.

What this vehicle can fail (anything else is refused with a reason, see
:func:`parse_request`):

* ``FAILURE_UNIT_SYSTEM_MOTOR``, instance 1..4 (rotors 1 front, 2 left, 3 rear, 4 right;
  0 all): ``OFF`` the rotor command is 0 whatever the autopilot sends (the rotor spins
  down with the motor lag); ``STUCK`` the command frozen at the value in force in the first
  period after the injection (also after a disarm: a stuck ESC); ``SLOW`` the rotor
  reaches only :data:`SLOW_SPEED_FRACTION` of the speed commanded (a worn motor or a
  current-limited ESC: the speed command is scaled).
* The attitude sensor, the 3DM-G (one unit, instance 1 or 0): ``FAILURE_UNIT_SENSOR_GYRO``;
  ``SENSOR_ACCEL`` and ``SENSOR_MAG`` name the same unit, since the 3DM-G's quaternion and
  rates come from its own gyros, accelerometers and magnetometers fused inside it, so any
  of them failing corrupts the one ``ATTITUDE_QUATERNION`` it gives.
* ``FAILURE_UNIT_SENSOR_BARO`` (instance 1 or 0): the ``HIL_SENSOR`` pressure.

Sensor failures: ``OFF`` no more samples; ``STUCK`` the last sample before the failure
repeated; ``GARBAGE`` random values (AHRS: a uniform random unit quaternion and rates
uniform within the gyro range; baro: a pressure uniform in the MS5534's range,
:data:`GARBAGE_PRESSURE_PA`); ``WRONG`` a fixed offset (AHRS: the attitude turned by
:data:`WRONG_ROLL_DEG` about the body x axis, ``q (x) q_x(10 deg)``, rates unchanged, a
mounting error; baro: the pressure of :data:`WRONG_HEIGHT_M` higher, ISA); ``INTERMITTENT``
each sample dropped with probability :data:`INTERMITTENT_DROP` (seeded).  ``OK`` clears
the failure of that unit and instance (0: all its instances).  Random values come from a
stream of their own, ``default_rng([seed, 2])``, drawn only while such a failure is
active, so a flight without failures is the same as before.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from autopilot import atmosphere
from autopilot import quaternion as quat
from mavlink_dialect import mavlink as _M
from sitl.ahrs import AhrsSample
from sitl.baro import BaroSample

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]

MOTORS = 4
SLOW_SPEED_FRACTION = 0.5
"""A ``SLOW`` rotor reaches this fraction of its commanded speed (a quarter of the thrust)."""
WRONG_ROLL_DEG = 10.0
"""A ``WRONG`` AHRS reports the attitude turned by this much about the body x axis."""
WRONG_HEIGHT_M = 20.0
"""A ``WRONG`` barometer reports the pressure of this much higher (ISA)."""
INTERMITTENT_DROP = 0.5
"""An ``INTERMITTENT`` sensor drops each sample with this probability (seeded)."""
GARBAGE_PRESSURE_PA = (30_000.0, 110_000.0)
"""A ``GARBAGE`` barometer reports pressures uniform in this range (the MS5534's, Pa)."""

MOTOR, AHRS, BARO = "motor", "AHRS", "baro"
_UNITS = {
    _M.FAILURE_UNIT_SYSTEM_MOTOR: MOTOR,
    _M.FAILURE_UNIT_SENSOR_GYRO: AHRS,
    _M.FAILURE_UNIT_SENSOR_ACCEL: AHRS,
    _M.FAILURE_UNIT_SENSOR_MAG: AHRS,
    _M.FAILURE_UNIT_SENSOR_BARO: BARO,
}
_INSTANCES = {MOTOR: MOTORS, AHRS: 1, BARO: 1}
TYPE_NAMES = {_M.FAILURE_TYPE_OK: "ok", _M.FAILURE_TYPE_OFF: "off",
              _M.FAILURE_TYPE_STUCK: "stuck", _M.FAILURE_TYPE_GARBAGE: "garbage",
              _M.FAILURE_TYPE_WRONG: "wrong", _M.FAILURE_TYPE_SLOW: "slow",
              _M.FAILURE_TYPE_DELAYED: "delayed",
              _M.FAILURE_TYPE_INTERMITTENT: "intermittent"}
_SUPPORTED = {
    MOTOR: {_M.FAILURE_TYPE_OFF, _M.FAILURE_TYPE_STUCK, _M.FAILURE_TYPE_SLOW},
    AHRS: {_M.FAILURE_TYPE_OFF, _M.FAILURE_TYPE_STUCK, _M.FAILURE_TYPE_GARBAGE,
           _M.FAILURE_TYPE_WRONG, _M.FAILURE_TYPE_INTERMITTENT},
}
_SUPPORTED[BARO] = _SUPPORTED[AHRS]


@dataclass(frozen=True, slots=True)
class Request:
    """One ``MAV_CMD_INJECT_FAILURE``: the unit, its ``FAILURE_TYPE``, the instances (1-based).

    ``unit`` is :data:`MOTOR`, :data:`AHRS` or :data:`BARO`.
    """

    unit: str
    type: int
    instances: tuple[int, ...]

    def describe(self) -> str:
        """``motor 1 off``, ``all motors stuck``, ``AHRS garbage``; ``baro`` for ``OK``."""
        name = "" if self.type == _M.FAILURE_TYPE_OK else " " + TYPE_NAMES[self.type]
        if self.unit != MOTOR:
            return f"{self.unit}{name}"
        if len(self.instances) == 1:
            return f"motor {self.instances[0]}{name}"
        return f"all motors{name}"


@dataclass(frozen=True, slots=True)
class Refusal:
    """Why a request cannot be carried out, and the ``MAV_RESULT`` that says so."""

    result: int
    reason: str


def _integer(v: float) -> int | None:
    return int(v) if math.isfinite(v) and v == int(v) else None


def parse_request(params: Sequence[float]) -> Request | Refusal:
    """The failure the params ask for (param1 unit, param2 type, param3 instance), or why not.

    UNSUPPORTED: a unit this vehicle does not have (GPS, battery, ...) or a type its unit
    cannot have (a garbage motor, a slow sensor, ``DELAYED``); DENIED: a param that is not
    an integer of the enums, or an instance the unit does not have.
    """
    unit_v, type_v, inst_v = (_integer(float(params[i])) for i in range(3))
    if unit_v is None or type_v is None or inst_v is None:
        return Refusal(_M.MAV_RESULT_DENIED,
                       "unit, type and instance (params 1-3) must be integers")
    if type_v not in TYPE_NAMES:
        return Refusal(_M.MAV_RESULT_DENIED, f"unknown failure type {type_v}")
    unit = _UNITS.get(unit_v)
    if unit is None:
        known = _M.enums["FAILURE_UNIT"].get(unit_v)
        name = (known.name.removeprefix("FAILURE_UNIT_").removeprefix("SENSOR_")
                .removeprefix("SYSTEM_").lower() if known else f"unit {unit_v}")
        return Refusal(_M.MAV_RESULT_UNSUPPORTED, f"no {name} on this vehicle")
    if type_v != _M.FAILURE_TYPE_OK and type_v not in _SUPPORTED[unit]:
        return Refusal(_M.MAV_RESULT_UNSUPPORTED,
                       f"{unit} {TYPE_NAMES[type_v]} is not simulated")
    count = _INSTANCES[unit]
    if not 0 <= inst_v <= count:
        return Refusal(_M.MAV_RESULT_DENIED,
                       f"{unit} instance {inst_v}: this vehicle has 1..{count} (0: all)")
    instances = tuple(range(1, count + 1)) if inst_v == 0 else (inst_v,)
    return Request(unit, type_v, instances)


class Failures:
    """The active failures and what they do to each period's commands and samples.

    ``rate_range_rad_s``: the gyro range, the bound of a ``GARBAGE`` AHRS's rates.
    """

    def __init__(self, seed: int, rate_range_rad_s: Vec3) -> None:
        self.seed = seed
        self.rate_range_rad_s = rate_range_rad_s
        self.clear()

    def clear(self) -> None:
        """No failure (at start and at a reset); the random stream starts again."""
        self.active: dict[tuple[str, int], int] = {}
        self._stuck_motor: dict[int, float] = {}
        self._last_ahrs: AhrsSample | None = None
        self._last_baro: BaroSample | None = None
        self._stuck_ahrs: AhrsSample | None = None
        self._stuck_baro: BaroSample | None = None
        self._rng = np.random.default_rng([self.seed, 2])

    def inject(self, request: Request) -> None:
        """Start (or, with ``OK``, clear) the failure of ``request``'s unit and instances."""
        for i in request.instances:
            key = (request.unit, i)
            self.active.pop(key, None)
            if request.unit == MOTOR:
                self._stuck_motor.pop(i, None)
            if request.type != _M.FAILURE_TYPE_OK:
                self.active[key] = request.type
        if request.unit == AHRS:
            self._stuck_ahrs = self._last_ahrs
        elif request.unit == BARO:
            self._stuck_baro = self._last_baro

    def command(self, params: Sequence[float]) -> tuple[int, str]:
        """Carry out one ``MAV_CMD_INJECT_FAILURE`` (params 1-3): its MAV_RESULT and text.

        ``sim: failure injected: motor 1 off``, ``sim: failure cleared: motor 1`` (both
        ACCEPTED), or the refusal's result and ``sim: failure rejected: <reason>``.
        """
        request = parse_request(params)
        if isinstance(request, Refusal):
            return request.result, f"sim: failure rejected: {request.reason}"
        self.inject(request)
        what = "cleared" if request.type == _M.FAILURE_TYPE_OK else "injected"
        return _M.MAV_RESULT_ACCEPTED, f"sim: failure {what}: {request.describe()}"

    def failure(self, unit: str, instance: int = 1) -> int:
        """The ``FAILURE_TYPE`` in force for a unit's instance (``FAILURE_TYPE_OK``: none)."""
        return self.active.get((unit, instance), _M.FAILURE_TYPE_OK)

    def motors(self, commands: Vec4) -> Vec4:
        """The normalised rotor commands the motors follow, given the autopilot's."""
        if not self.active:
            return commands
        out = list(commands)
        for i in range(MOTORS):
            kind = self.failure(MOTOR, i + 1)
            if kind == _M.FAILURE_TYPE_OFF:
                out[i] = 0.0
            elif kind == _M.FAILURE_TYPE_STUCK:
                out[i] = self._stuck_motor.setdefault(i + 1, out[i])
            elif kind == _M.FAILURE_TYPE_SLOW:
                out[i] = SLOW_SPEED_FRACTION * out[i]
        return out[0], out[1], out[2], out[3]

    def ahrs(self, sample: AhrsSample) -> AhrsSample | None:
        """What the AHRS sends instead of ``sample`` (None: nothing this period)."""
        kind = self.failure(AHRS)
        if kind == _M.FAILURE_TYPE_OK:
            self._last_ahrs = sample
            return sample
        if kind == _M.FAILURE_TYPE_OFF:
            return None
        if kind == _M.FAILURE_TYPE_STUCK:
            if self._stuck_ahrs is None:  # failed before its first sample: the first one
                self._stuck_ahrs = sample
            return self._stuck_ahrs
        if kind == _M.FAILURE_TYPE_GARBAGE:
            g = self._rng.standard_normal(4)
            g = g / float(np.linalg.norm(g))
            r = self._rng.uniform(-1.0, 1.0, 3) * np.asarray(self.rate_range_rad_s)
            return AhrsSample((float(g[0]), float(g[1]), float(g[2]), float(g[3])),
                              (float(r[0]), float(r[1]), float(r[2])))
        if kind == _M.FAILURE_TYPE_WRONG:
            return AhrsSample(_roll_offset(sample.q, math.radians(WRONG_ROLL_DEG)),
                              sample.omega_rad_s)
        return None if self._rng.random() < INTERMITTENT_DROP else sample

    def baro(self, sample: BaroSample | None) -> BaroSample | None:
        """What the barometer sends instead of ``sample`` (None: nothing this period)."""
        if sample is None:
            return None
        kind = self.failure(BARO)
        if kind == _M.FAILURE_TYPE_OK:
            self._last_baro = sample
            return sample
        if kind == _M.FAILURE_TYPE_OFF:
            return None
        if kind == _M.FAILURE_TYPE_STUCK:
            if self._stuck_baro is None:
                self._stuck_baro = sample
            return self._stuck_baro
        if kind == _M.FAILURE_TYPE_GARBAGE:
            p = float(self._rng.uniform(*GARBAGE_PRESSURE_PA))
            return BaroSample(p, sample.temperature_c, atmosphere.altitude_m(p))
        if kind == _M.FAILURE_TYPE_WRONG:
            alt = atmosphere.altitude_m(sample.pressure_pa) + WRONG_HEIGHT_M
            return BaroSample(atmosphere.pressure_pa(alt), sample.temperature_c, alt)
        return None if self._rng.random() < INTERMITTENT_DROP else sample


def _roll_offset(q: Sequence[float], angle_rad: float) -> tuple[float, float, float, float]:
    """``q (x) [cos(a/2), sin(a/2), 0, 0]``: ``q`` turned by ``a`` about its body x axis."""
    turn = (math.cos(angle_rad / 2.0), math.sin(angle_rad / 2.0), 0.0, 0.0)
    r = quat.multiply([float(v) for v in q], turn)
    return (float(r[0]), float(r[1]), float(r[2]), float(r[3]))
