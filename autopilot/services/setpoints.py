"""SET_ATTITUDE_TARGET: the offboard reference (rules in :mod:`autopilot.target`).

A rejected setpoint (zero, NaN or infinite quaternion, rate-only setpoints, a non-finite
thrust) is answered by a STATUSTEXT to the sender and the previous reference is kept.
An accepted one is held float32-exact, so that the logged ATTITUDE_TARGET is what the law
used, and refreshes the offboard setpoint stream (``COM_OF_LOSS_T``).

The thrust-ignore bit (ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE, 64) asks the vertical
controller to hold the height in OFFBOARD (:mod:`autopilot.modes`); a setpoint with it is
rejected (STATUSTEXT, previous reference kept) while there is no height estimate.
"""

from __future__ import annotations

import array
from typing import Any

from autopilot.core import FlightCore
from autopilot.services.effects import Effect, Text
from autopilot.target import (
    THROTTLE_IGNORE,
    AttitudeTarget,
    TargetRejected,
    apply_set_attitude_target,
)
from mavlink_dialect import mavlink

_M = mavlink


def set_attitude_target(core: FlightCore, msg: Any) -> list[Effect]:
    """Apply one SET_ATTITUDE_TARGET to the offboard reference."""
    if not core.for_us(msg):
        return []
    st = core.state
    now = core.now_us
    ignore = bool(msg.type_mask & THROTTLE_IGNORE)
    if ignore and not st.height.valid(now):
        return [Text(_M.MAV_SEVERITY_WARNING, "attitude target rejected: thrust ignored "
                     "(height hold) needs a height estimate: no barometer data",
                     to_sender=True)]
    try:
        target, warnings = apply_set_attitude_target(
            st.target, type_mask=msg.type_mask, q=msg.q,
            body_rates_rad_s=(msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
            thrust=msg.thrust, thrust_body=getattr(msg, "thrust_body", None), now_us=now)
    except TargetRejected as exc:
        return [Text(_M.MAV_SEVERITY_WARNING, f"attitude target rejected: {exc}",
                     to_sender=True)]
    q0, q1, q2, q3, thrust = array.array("f", (*target.q, target.thrust)).tolist()
    st.target = AttitudeTarget(q=(q0, q1, q2, q3), thrust=thrust, updated_us=target.updated_us)
    st.last_setpoint_us = now
    st.thrust_ignore = ignore
    return [Text(_M.MAV_SEVERITY_INFO, text, to_sender=True) for text in warnings]
