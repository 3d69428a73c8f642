"""Manual control: sticks to an attitude, a heading rate, a thrust and a climb rate (pure).

PX4's interpretation of the sticks (``manual_control_setpoint``; MAVLink MANUAL_CONTROL
``x, y, r`` in -1000..1000 and ``z`` in 0..1000, divided by 1000 here), as its
multicopter attitude controller does in STABILIZED (``mc_att_control``,
``generate_attitude_setpoint``) and its altitude flight task in ALTCTL
(``FlightTaskManualAltitude``):

- Tilt (roll, pitch): the stick vector ``v = tilt_max (y, -x)`` (roll about the body x
  axis, pitch about the body y axis; forward stick, ``x > 0``, pitches the nose down) is
  limited to ``|v| <= tilt_max`` (``MPC_MAN_TILT_MAX``), so a diagonal tilts by no more than
  the maximum, and read as an axis-angle rotation of angle ``|v|`` about the horizontal axis
  ``(v_x, v_y, 0) / |v|``: ``q_tilt = [cos(|v|/2), sin(|v|/2) v_x/|v|, sin(|v|/2) v_y/|v|, 0]``.
- Heading: ``yaw_sp += clamp(r * MPC_MAN_Y_MAX, +-yaw_rate_limit) * dt`` (wrapped to
  [-pi, pi)): PX4's rate up to the limit, which is the law's.  By Corollary 1 the vehicle
  turns no faster than ``rho_3`` (``ATT_RHO_Z``); following a heading ramp at ``omega`` holds
  the error at ``qe_3 = -omega / rho_3`` (the rate term balancing the attitude term of eq.
  (26)), so a setpoint faster than ``rho_3`` runs away and the sign selection turns the
  vehicle back and forth.  :data:`YAW_RATE_MARGIN` x ``rho_3`` (90 deg/s with the paper's gains,
  where PX4's default MPC_MAN_Y_MAX is 150 deg/s) keeps the error below 130 deg.
- Reference: ``q_ref = q_z(yaw_sp) (x) q_tilt`` (PX4 adds the yaw that the axis-angle tilt
  carries to the yaw setpoint, which is this product).
- Thrust (STABILIZED, PX4's ``MPC_THR_CURVE`` = 0, "rescale to hover thrust"): the stick
  ``s = 2 z - 1`` in -1..1 is mapped piecewise linearly through (-1, thrust_min),
  (0, MPC_THR_HOVER), (1, thrust_max).
- Climb rate (ALTCTL, positive up): ``s`` with PX4's rescaled deadzone
  ``d = sign(s) max(0, |s| - dz) / (1 - dz)`` (``MPC_HOLD_DZ``), then
  ``d * MPC_Z_VEL_MAX_UP`` up and ``d * MPC_Z_VEL_MAX_DN`` down; 0 inside the deadzone (the
  vertical controller holds the height there).  PX4's exponential curve
  (``MPC_Z_MAN_EXPO``) is not applied: the climb rate is linear in the stick past the
  deadzone.

Out-of-range or non-finite stick values are clamped into range (NaN reads as centred,
throttle at mid stick); the service (:mod:`autopilot.services.manual_control`) refuses
such messages before they get here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from autopilot.quaternion import Quat


@dataclass(frozen=True, slots=True)
class Sticks:
    """Normalised sticks as MANUAL_CONTROL carries them (PX4's interpretation)."""

    x: float  # pitch, -1..1, forward (nose down) positive
    y: float  # roll, -1..1, right positive
    z: float  # throttle, 0..1 (MANUAL_CONTROL z 0..1000)
    r: float  # yaw, -1..1, clockwise (seen from above) positive


CENTRED = Sticks(0.0, 0.0, 0.5, 0.0)
"""All sticks centred, the throttle at mid stick (hover thrust; height hold in ALTCTL)."""


@dataclass(frozen=True, slots=True)
class ManualConfig:
    """The parameters of the stick mapping (PX4 names)."""

    tilt_max_deg: float        # MPC_MAN_TILT_MAX
    yaw_rate_max_deg_s: float  # MPC_MAN_Y_MAX
    hover_thrust: float        # MPC_THR_HOVER (0..1): mid stick in STABILIZED
    z_vel_max_up_m_s: float    # MPC_Z_VEL_MAX_UP
    z_vel_max_dn_m_s: float    # MPC_Z_VEL_MAX_DN
    hold_dz: float             # MPC_HOLD_DZ (stick deadzone around centre, 0..1)
    thrust_min: float = 0.0    # MPC_THR_MIN (0..1): throttle stick fully down
    thrust_max: float = 1.0    # MPC_THR_MAX (0..1): throttle stick fully up
    yaw_rate_limit_deg_s: float = math.inf  # bound of |r| x MPC_MAN_Y_MAX: YAW_RATE_MARGIN x
    #                                         ATT_RHO_Z (see the module docstring)


YAW_RATE_MARGIN = 0.9
"""The fraction of the law's yaw slew limit ``rho_3`` a yaw stick may command (measured:
90 deg/s tracked at 88 deg/s on the test stand, 150 deg/s swings back and forth)."""


class ManualSetpoint(NamedTuple):
    """What the sticks command for one control step."""

    q_ref: Quat                # attitude reference: tilt from x, y; heading yaw_sp
    yaw_sp_rad: float          # the integrated heading setpoint after this step
    thrust: float              # 0..1, STABILIZED's direct thrust (hover at mid stick)
    climb_rate_m_s: float      # ALTCTL's climb-rate setpoint, POSITIVE UP; 0 in the deadzone


def _clamp(v: float, lo: float, hi: float, nan: float) -> float:
    if v != v:  # NaN
        return nan
    return lo if v < lo else (hi if v > hi else v)


def wrap_pi(a_rad: float) -> float:
    """``a`` wrapped to [-pi, pi)."""
    if -math.pi <= a_rad < math.pi:
        return a_rad
    return (a_rad + math.pi) % (2.0 * math.pi) - math.pi


def tilt_quaternion(x: float, y: float, tilt_max_rad: float) -> Quat:
    """The tilt of the pitch (``x``) and roll (``y``) sticks: PX4's axis-angle of ``v``.

    ``v = tilt_max (y, -x)`` limited to ``|v| <= tilt_max``; the rotation of angle ``|v|``
    about the horizontal body axis ``(v_x, v_y, 0) / |v|`` (scalar first).
    """
    vx, vy = tilt_max_rad * y, -tilt_max_rad * x
    angle = math.hypot(vx, vy)
    if angle == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    if angle > tilt_max_rad:
        vx, vy, angle = vx * tilt_max_rad / angle, vy * tilt_max_rad / angle, tilt_max_rad
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), s * vx, s * vy, 0.0)


def stabilized_thrust(z: float, cfg: ManualConfig) -> float:
    """PX4's ``MPC_THR_CURVE`` 0: throttle ``z`` (0..1) through (0, min), (.5, hover), (1, max)."""
    s = 2.0 * z - 1.0
    if s < 0.0:
        return cfg.hover_thrust + (cfg.hover_thrust - cfg.thrust_min) * s
    return cfg.hover_thrust + (cfg.thrust_max - cfg.hover_thrust) * s


def climb_rate_m_s(z: float, cfg: ManualConfig) -> float:
    """ALTCTL's climb rate (m/s, positive up) of throttle ``z`` (0..1), deadzone ``MPC_HOLD_DZ``."""
    s = 2.0 * z - 1.0
    dz = cfg.hold_dz
    if abs(s) <= dz or dz >= 1.0:
        return 0.0
    d = math.copysign((abs(s) - dz) / (1.0 - dz), s)
    return d * (cfg.z_vel_max_up_m_s if d > 0.0 else cfg.z_vel_max_dn_m_s)


def manual_setpoint(sticks: Sticks, yaw_sp_rad: float, dt_s: float,
                    cfg: ManualConfig) -> ManualSetpoint:
    """The setpoint of ``sticks`` after one step of ``dt_s`` from heading ``yaw_sp_rad``.

    Pure; call once per control step (``dt_s`` = the control period).  The returned
    ``yaw_sp_rad`` is the heading to pass to the next call.
    """
    x = _clamp(sticks.x, -1.0, 1.0, 0.0)
    y = _clamp(sticks.y, -1.0, 1.0, 0.0)
    z = _clamp(sticks.z, 0.0, 1.0, 0.5)
    r = _clamp(sticks.r, -1.0, 1.0, 0.0)
    lim = cfg.yaw_rate_limit_deg_s
    rate_deg_s = min(max(r * cfg.yaw_rate_max_deg_s, -lim), lim)
    yaw = wrap_pi(yaw_sp_rad + math.radians(rate_deg_s) * dt_s)
    q0, q1, q2, _ = tilt_quaternion(x, y, math.radians(cfg.tilt_max_deg))
    cz, sz = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    # q_z(yaw) (x) q_tilt with q_z = [cz, 0, 0, sz] and q_tilt = [q0, q1, q2, 0].
    q_ref = (cz * q0, cz * q1 - sz * q2, cz * q2 + sz * q1, sz * q0)
    return ManualSetpoint(q_ref, yaw, stabilized_thrust(z, cfg), climb_rate_m_s(z, cfg))


def sticks_fresh(sticks_us: int | None, now_us: int, loss_s: float) -> bool:
    """True when the last stick input is younger than ``loss_s`` (``COM_RC_LOSS_T``).

    False when there was none (``sticks_us`` None), and when its time is after ``now_us``
    (the clock started again: a new simulator in lockstep).
    """
    return sticks_us is not None and 0 <= now_us - sticks_us < loss_s * 1e6


# ----------------------------------------------------------------------------- RC channels
RC_MIN_US, RC_TRIM_US, RC_MAX_US = 1000, 1500, 2000
"""PX4's default RC calibration (``RCx_MIN``, ``RCx_TRIM``, ``RCx_MAX``)."""
RC_UNUSED = 65535
"""RC_CHANNELS: UINT16_MAX, "the channel is unused"."""
_HALF_US = (RC_MAX_US - RC_MIN_US) / 2.0


def channel_sticks(channels: Sequence[int | None], rc_map: Sequence[int]) -> Sticks | None:
    """The sticks of RC pulses (us; None: not given) through ``rc_map``.

    ``rc_map``: the 1-based channels of roll, pitch, throttle and yaw (``RC_MAP_*``).
    Throttle ``(pwm - 1000) / 1000``, the others ``(pwm - 1500) / 500`` (PX4 uncalibrated:
    a longer pulse is right roll, nose down, clockwise yaw).  A stick whose channel is not
    given rests at centre (throttle at mid stick); None while none of the four is given.
    """
    pwm = [channels[c - 1] if 1 <= c <= len(channels) else None for c in rc_map]
    if all(p is None for p in pwm):
        return None
    roll, pitch, thr, yaw = ((RC_TRIM_US if p is None else p) for p in pwm)
    return Sticks(x=(pitch - RC_TRIM_US) / _HALF_US, y=(roll - RC_TRIM_US) / _HALF_US,
                  z=(thr - RC_MIN_US) / (RC_MAX_US - RC_MIN_US),
                  r=(yaw - RC_TRIM_US) / _HALF_US)


def stick_pulses(sticks: Sticks, rc_map: Sequence[int], count: int = 18) -> list[int]:
    """The inverse of :func:`channel_sticks`: ``count`` pulses (us).

    Each stick on its ``rc_map`` channel, within 1000..2000; the other channels
    :data:`RC_UNUSED`.
    """
    chans = [RC_UNUSED] * count
    pulses = (RC_TRIM_US + _HALF_US * sticks.y, RC_TRIM_US + _HALF_US * sticks.x,
              RC_MIN_US + (RC_MAX_US - RC_MIN_US) * sticks.z, RC_TRIM_US + _HALF_US * sticks.r)
    for channel, pulse in zip(rc_map, pulses, strict=True):
        if 1 <= channel <= count and pulse == pulse:
            chans[channel - 1] = min(max(round(pulse), RC_MIN_US), RC_MAX_US)
    return chans
