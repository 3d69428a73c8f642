"""The attitude reference, and how a SET_ATTITUDE_TARGET message changes it.

``type_mask`` bits (MAVLink ATTITUDE_TARGET_TYPEMASK): 1, 2, 4 ignore the body roll, pitch
and yaw rates; 32 takes the thrust from ``thrust_body``; 64 ignores the throttle; 128
ignores the attitude.  The bounded law (28) tracks an attitude, not rates: non-zero rate
setpoints are ignored with a warning, and a rates-only setpoint is rejected.  A zero,
NaN or infinite quaternion, or a non-finite thrust, is rejected and the previous
reference kept.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot import quaternion as quat

ROLL_RATE_IGNORE = 1
PITCH_RATE_IGNORE = 2
YAW_RATE_IGNORE = 4
THRUST_BODY_SET = 32
THROTTLE_IGNORE = 64
ATTITUDE_IGNORE = 128


class TargetRejected(ValueError):
    """A setpoint that cannot be used; the message says why."""


@dataclass(frozen=True, slots=True)
class AttitudeTarget:
    """Reference attitude (body FRD to NED) and collective thrust (0..1 of the maximum)."""

    q: quat.Quat = quat.IDENTITY
    thrust: float = 0.0
    updated_us: int | None = None


def apply_set_attitude_target(
    target: AttitudeTarget,
    *,
    type_mask: int,
    q: Sequence[float],
    body_rates_rad_s: Sequence[float],
    thrust: float,
    thrust_body: Sequence[float] | None,
    now_us: int,
) -> tuple[AttitudeTarget, list[str]]:
    """New target from the fields of a SET_ATTITUDE_TARGET, and warnings to report.

    Raises :class:`TargetRejected`; the caller then keeps ``target``.
    """
    warnings: list[str] = []
    rates_given = [r for bit, r in zip((1, 2, 4), body_rates_rad_s, strict=True)
                   if not type_mask & bit]
    new_q = target.q
    if type_mask & ATTITUDE_IGNORE:
        if any(r != 0.0 for r in rates_given):
            raise TargetRejected("rate setpoints are not supported: the bounded law tracks "
                                 "an attitude")
    else:
        normal = quat.normalized(q)
        if normal is None:
            raise TargetRejected("zero, NaN or infinite quaternion")
        new_q = normal
        if any(r != 0.0 for r in rates_given):
            warnings.append("body rate setpoints ignored: the bounded law tracks attitude")
    new_thrust = target.thrust
    if not type_mask & THROTTLE_IGNORE:
        value = -thrust_body[2] if (type_mask & THRUST_BODY_SET and thrust_body) else thrust
        if not math.isfinite(value):
            raise TargetRejected("thrust is not a finite number")
        if not 0.0 <= value <= 1.0:
            warnings.append(f"thrust {value:g} clipped to [0, 1]")
            value = min(max(value, 0.0), 1.0)
        new_thrust = value
    return AttitudeTarget(q=new_q, thrust=new_thrust, updated_us=now_us), warnings
