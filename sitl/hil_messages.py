"""The MAVLink HIL messages of ``sitl serve``: built from the plant, read into the simulator.

Pure functions: no sockets, no clock.  Each control period ``k`` (sample time
``t_k = plant.t_us`` us) the simulator sends

* ``HIL_STATE_QUATERNION`` (:func:`hil_state_quaternion`), ground truth: ``time_usec = t_k``,
  attitude, body rates (rad/s), lat/lon (degE7) of the NED position around PX4's default home
  (47.397742 N, 8.545594 E, PX4's azimuthal equidistant projection, :func:`ned_to_geodetic`),
  ``alt = 488000 mm + altitude above ground``, NED velocity (cm/s), ``ind/true_airspeed`` =
  horizontal speed (cm/s), and ``x/y/zacc`` the specific force in body FRD axes (mG,
  1 g = 9.80665 m/s^2, :func:`specific_force_body`): ``(F_ext_b - T e3) / m`` in the air,
  ``C(q) (-g e3)`` (-1000 mG on z when level) while the vehicle is held or on the ground;
* ``ATTITUDE_QUATERNION`` (:func:`attitude_quaternion`), the AHRS sample of
  :meth:`sitl.plant.Plant.sample`: ``time_boot_ms = t_k // 1000``, q, body rates (rad/s),
  ``repr_offset_q`` zero;
* ``HIL_SENSOR`` (:func:`hil_sensor`), when a barometer sample is due (:mod:`sitl.baro`),
  before the other two: ``time_usec = t_k``, ``abs_pressure`` (hPa), ``pressure_alt``
  (m AMSL, the ISA altitude of that pressure), ``temperature`` (deg C), ``diff_pressure``
  and the IMU and magnetometer fields 0, ``fields_updated`` the three pressure bits
  (:data:`BARO_FIELDS`), ``id`` 0;
* ``NAMED_VALUE_FLOAT`` ``ROT1_RAD_S`` .. ``ROT4_RAD_S`` (:func:`rotor_speed_payloads`), the
  rotor speeds (rad/s) at ``time_boot_ms = t_k // 1000``, every few periods, which the
  autopilot streams as ESC_STATUS rpm and ESC_INFO, as PX4 does, so that a stopped rotor
  (failure injection) shows.

It reads ``BA_DISTURBANCE`` with :func:`disturbance_from_message` (``HIL_ACTUATOR_CONTROLS``
with :meth:`ActuatorCommand.from_message`); :func:`release_timing` gives the timing of one
sent before the release that acts as in ``sitl simulate``.
"""

from __future__ import annotations

import functools
import math
import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from airframe.capability import Capability
from airframe.vehicle import load_vehicle
from autopilot.quaternion import ned_to_body
from mavlink_dialect import mavlink
from mavlink_dialect.constants import HOME_ALT_MM, HOME_LAT_DEG, HOME_LON_DEG
from mavlink_dialect.fastcodec import payload_packer, text_payload_packer
from sitl.ahrs import AhrsSample
from sitl.baro import BaroSample
from sitl.disturbance import HALF_US_S, AfterRelease, Disturbance, Frame, TimeBase

RELEASE_TEXT = "sim: released at t={t:.3f} s"
"""The simulator's INFO STATUSTEXT at the release (``t``: simulated time, s), formatted."""
RELEASED = re.compile(r"released at t=([-\d.eE+]+)")
""":data:`RELEASE_TEXT` as ground stations read it: group 1 is the release time (s)."""
RESET_TEXT = "sim: reset at t={t:.3f} s to {state}"
"""The simulator's INFO STATUSTEXT of an accepted reset (it clears waiting disturbances)."""

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]

#: Earth radius of PX4's map projection (m).
EARTH_RADIUS_M = 6_371_000.0
#: 1 g for the mG unit of HIL_STATE_QUATERNION (m/s^2).
STANDARD_GRAVITY_M_S2 = 9.80665

_INT16 = (-32768, 32767)
_UINT16 = (0, 65535)
_INT32 = (-(2**31), 2**31 - 1)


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
    x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0 or not math.isfinite(c):
        return lat0_deg, lon0_deg
    lon0 = math.radians(lon0_deg)
    sin_lat0, cos_lat0 = _sin_cos_deg(lat0_deg)
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * sin_lat0 + x * sin_c * cos_lat0 / c)
    lon = lon0 + math.atan2(y * sin_c, c * cos_lat0 * cos_c - x * sin_lat0 * sin_c)
    return math.degrees(lat), math.degrees(lon)


@functools.lru_cache(maxsize=8)
def _sin_cos_deg(angle_deg: float) -> tuple[float, float]:
    """``sin`` and ``cos`` of an angle in degrees (the home latitude: computed once)."""
    a = math.radians(angle_deg)
    return math.sin(a), math.cos(a)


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


def _int(value: float, bounds: tuple[int, int]) -> int:
    """:func:`clamp_int`, with the common case (inside the range) first."""
    lo, hi = bounds
    if lo < value < hi:  # False for NaN
        return round(value)
    return clamp_int(value, bounds)


def hil_state_quaternion_fields(
    *, t_us: int, q: Sequence[float], omega_rad_s: Sequence[float], position_m: Vec3,
    velocity_m_s: Vec3, specific_force_m_s2: Vec3,
) -> tuple[Any, ...]:
    """The fields of :func:`hil_state_quaternion`, in the message class's argument order."""
    north, east, down = position_m
    lat, lon = ned_to_geodetic(north, east)
    vx, vy, vz = velocity_m_s
    w1, w2, w3 = omega_rad_s
    fx, fy, fz = specific_force_m_s2
    g = STANDARD_GRAVITY_M_S2
    ax, ay, az = fx * 1000.0 / g, fy * 1000.0 / g, fz * 1000.0 / g
    speed = 100.0 * math.hypot(vx, vy)
    q0, q1, q2, q3 = q
    # _int(value, bounds) written out (one call less per field): inside the range, round.
    lat7, lon7, alt_mm = lat * 1e7, lon * 1e7, HOME_ALT_MM - 1000.0 * down
    v1, v2, v3 = 100.0 * vx, 100.0 * vy, 100.0 * vz
    lo32, hi32 = _INT32
    lo16, hi16 = _INT16
    lo_u16, hi_u16 = _UINT16
    airspeed = round(speed) if lo_u16 < speed < hi_u16 else clamp_int(speed, _UINT16)
    return (t_us, [float(q0), float(q1), float(q2), float(q3)], w1, w2, w3,
            round(lat7) if lo32 < lat7 < hi32 else clamp_int(lat7, _INT32),
            round(lon7) if lo32 < lon7 < hi32 else clamp_int(lon7, _INT32),
            round(alt_mm) if lo32 < alt_mm < hi32 else clamp_int(alt_mm, _INT32),
            round(v1) if lo16 < v1 < hi16 else clamp_int(v1, _INT16),
            round(v2) if lo16 < v2 < hi16 else clamp_int(v2, _INT16),
            round(v3) if lo16 < v3 < hi16 else clamp_int(v3, _INT16),
            airspeed, airspeed,
            round(ax) if lo16 < ax < hi16 else clamp_int(ax, _INT16),
            round(ay) if lo16 < ay < hi16 else clamp_int(ay, _INT16),
            round(az) if lo16 < az < hi16 else clamp_int(az, _INT16))


def hil_state_quaternion(
    *, t_us: int, q: Sequence[float], omega_rad_s: Sequence[float], position_m: Vec3,
    velocity_m_s: Vec3, specific_force_m_s2: Vec3,
) -> Any:
    """``HIL_STATE_QUATERNION`` of the true state (see the module docstring for the units)."""
    return mavlink.MAVLink_hil_state_quaternion_message(*hil_state_quaternion_fields(
        t_us=t_us, q=q, omega_rad_s=omega_rad_s, position_m=position_m,
        velocity_m_s=velocity_m_s, specific_force_m_s2=specific_force_m_s2))


_NO_OFFSET = [0.0, 0.0, 0.0, 0.0]


def attitude_quaternion_fields(t_us: int, sample: AhrsSample) -> tuple[Any, ...]:
    """The fields of :func:`attitude_quaternion`, in the message class's argument order."""
    q0, q1, q2, q3 = sample.q
    w1, w2, w3 = sample.omega_rad_s
    return ((t_us // 1000) % 2**32, q0, q1, q2, q3, w1, w2, w3, _NO_OFFSET)


def attitude_quaternion(t_us: int, sample: AhrsSample) -> Any:
    """``ATTITUDE_QUATERNION`` of one AHRS sample taken at ``t_us``."""
    *fields, _ = attitude_quaternion_fields(t_us, sample)
    return mavlink.MAVLink_attitude_quaternion_message(*fields, [0.0, 0.0, 0.0, 0.0])


ROTOR_NAMES = tuple(f"ROT{i}_RAD_S" for i in range(1, 5))
"""NAMED_VALUE_FLOAT names of the rotor speeds (rad/s), rotors 1 front, 2 left, 3 rear, 4 right."""
_ROTOR_NAMES_B = tuple(name.encode() for name in ROTOR_NAMES)
_PACK_NAMED = text_payload_packer("NAMED_VALUE_FLOAT")


def rotor_speed_payloads(t_us: int, speeds_rad_s: Sequence[float]) -> tuple[Any, ...]:
    """The four rotor speeds (rad/s) at ``t_us``, one ``NAMED_VALUE_FLOAT`` each, packed once.

    Fast-codec payloads (:func:`~mavlink_dialect.fastcodec.text_payload_packer`; the
    message objects with ``BA_FASTCODEC=0``) whose frames are those of
    ``MAVLink_named_value_float_message(time_boot_ms, name, speed)``, ``time_boot_ms``
    ``t_us // 1000`` (mod 2**32), for the names of :data:`ROTOR_NAMES`.
    """
    t_ms = (t_us // 1000) % 2**32
    n1, n2, n3, n4 = _ROTOR_NAMES_B
    w1, w2, w3, w4 = speeds_rad_s
    pack = _PACK_NAMED
    return (pack(t_ms, n1, float(w1)), pack(t_ms, n2, float(w2)), pack(t_ms, n3, float(w3)),
            pack(t_ms, n4, float(w4)))


#: ``fields_updated`` of a barometer-only HIL_SENSOR (bits 9, 11, 12).
BARO_FIELDS = (mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE | mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT
               | mavlink.HIL_SENSOR_UPDATED_TEMPERATURE)


def hil_sensor_fields(t_us: int, sample: BaroSample) -> tuple[Any, ...]:
    """The fields of :func:`hil_sensor`, in the message class's argument order."""
    return (t_us, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sample.pressure_pa / 100.0, 0.0,
            sample.pressure_alt_m, sample.temperature_c, BARO_FIELDS, 0)


def hil_sensor(t_us: int, sample: BaroSample) -> Any:
    """``HIL_SENSOR`` carrying one barometer sample taken at ``t_us`` (pressure in hPa)."""
    return mavlink.MAVLink_hil_sensor_message(*hil_sensor_fields(t_us, sample))


_PACK_SENSOR = payload_packer("HIL_SENSOR")
_PACK_STATE = payload_packer("HIL_STATE_QUATERNION")
_PACK_ATTITUDE = payload_packer("ATTITUDE_QUATERNION")


class PeriodMessages:
    """The sample messages of one period, from their fields (``*_fields`` above).

    ``wire``: what is sent, in wire order (HIL_SENSOR when due, HIL_STATE_QUATERNION,
    ATTITUDE_QUATERNION when the AHRS gave a sample), each packed once as a
    :class:`mavlink_dialect.fastcodec.Payload`; :meth:`objects` gives the same messages as
    pymavlink objects (built on first use, for code that reads their fields).
    """

    __slots__ = ("sensor_fields", "state_fields", "attitude_fields", "wire", "_objects")

    def __init__(self, sensor_fields: tuple[Any, ...] | None, state_fields: tuple[Any, ...],
                 attitude_fields: tuple[Any, ...] | None) -> None:
        self.sensor_fields = sensor_fields
        self.state_fields = state_fields
        self.attitude_fields = attitude_fields
        state = _PACK_STATE(*state_fields)
        if attitude_fields is None:
            wire: tuple[Any, ...] = (state,)
        else:
            wire = (state, _PACK_ATTITUDE(*attitude_fields))
        self.wire = wire if sensor_fields is None else (_PACK_SENSOR(*sensor_fields), *wire)
        self._objects: tuple[Any, Any, Any] | None = None

    def objects(self) -> tuple[Any, Any, Any]:
        """``(HIL_SENSOR or None, HIL_STATE_QUATERNION, ATTITUDE_QUATERNION or None)``."""
        if self._objects is None:
            s, a = self.sensor_fields, self.attitude_fields
            self._objects = (
                None if s is None else mavlink.MAVLink_hil_sensor_message(*s),
                mavlink.MAVLink_hil_state_quaternion_message(*self.state_fields),
                None if a is None else mavlink.MAVLink_attitude_quaternion_message(
                    *a[:-1], [0.0, 0.0, 0.0, 0.0]))
        return self._objects


#: Motor commands drop to 0 after this much simulated time without a command (s).
ESC_TIMEOUT_S = 0.5
ZERO4: Vec4 = (0.0, 0.0, 0.0, 0.0)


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
        return ZERO4
    return command.motors


def disturbance_from_message(msg: Any, now_s: float, capability: Capability | None = None
                             ) -> Disturbance | AfterRelease | str:
    """The disturbance a ``BA_DISTURBANCE`` asks for, or why not.

    ``time_base`` (:class:`~sitl.disturbance.TimeBase`, 0 when the sender has no such
    extension field) SIMULATION: a :class:`~sitl.disturbance.Disturbance` at
    ``start_time_usec`` of simulated time, 0 meaning ``now_s`` (s); RELEASE: an
    :class:`~sitl.disturbance.AfterRelease`, ``start_time_usec`` after the release (0: at
    it).  Refused beyond the bounds of ``capability``
    (:meth:`airframe.capability.Capability.disturbance_reason`: at most twice the
    deliverable torque per axis and the maximum thrust, at most 600 s; None stands for the
    paper's vehicle), in an unknown frame or time base.
    """
    torque = tuple(float(v) for v in msg.torque_nm)
    force = tuple(float(v) for v in msg.force_n)
    duration = float(msg.duration_s)
    if capability is None:
        capability = _paper_capability()
    reason = capability.disturbance_reason(torque, force, duration)
    if reason is not None:
        return reason
    if msg.frame not in (Frame.BODY, Frame.WORLD):
        return f"unknown frame {msg.frame}"
    base = msg.time_base
    if base not in (TimeBase.SIMULATION, TimeBase.RELEASE):
        return f"unknown time_base {base}"
    after_release = base == TimeBase.RELEASE
    start = msg.start_time_usec / 1e6 if msg.start_time_usec or after_release else now_s
    d = Disturbance(start_s=start, duration_s=duration, torque_nm=torque,  # type: ignore[arg-type]
                    force_n=force, frame=Frame(msg.frame))  # type: ignore[arg-type]
    return AfterRelease(d) if after_release else d


_EDGE_S = 1e-9
"""A disturbance's end this close to a period's start (s) is taken as ambiguous."""


def release_timing(d: Disturbance, period_s: float) -> tuple[int, float]:
    """``start_time_usec`` after the release and duration (s) acting as ``d`` in process.

    For a ``BA_DISTURBANCE`` of time base RELEASE (``gcs fly``).  ``sitl simulate``
    applies ``d`` over the periods ``j0 <= j < j1`` of
    :meth:`~sitl.disturbance.Disturbance.periods`.  The start is ``j0 T`` in whole
    microseconds rounded down: the simulator, which compares a period's time with the start
    less half a microsecond, then finds it active from ``j0`` on, with half a microsecond
    of margin either way at any rate (``d.start_s`` rounded could be a period late; so could
    ``j0 T`` rounded to the nearest, when it ends in exactly .5 us, as at 128 Hz); the
    duration what is left to ``d``'s end, unless on the wire (float32) that end would move to
    another period: then the middle of period ``j1 - 1``.
    """
    periods = d.periods(period_s)
    start_us = math.floor(periods.start * period_s * 1e6)
    if not periods:
        return start_us, 0.0
    start_s, stop = start_us * 1e-6, periods.stop

    def ends_in_time(duration_s: float) -> bool:  # as the simulator compares, with margin
        end = start_s + duration_s - HALF_US_S
        return (stop - 1) * period_s + _EDGE_S < end <= stop * period_s - _EDGE_S

    duration = _float32(d.start_s + d.duration_s - start_s)
    if ends_in_time(duration):
        return start_us, duration
    return start_us, _float32((stop - 0.5) * period_s + HALF_US_S - start_s)


def _float32(value: float) -> float:
    """``value`` as the wire's float32 carries it."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


@functools.cache
def _paper_capability() -> Capability:
    return Capability.of(load_vehicle())
