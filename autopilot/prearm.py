"""The pre-arm check: whether the vehicle would arm now, and why not (one place).

Used by the arming command (MAV_CMD_COMPONENT_ARM_DISARM refuses with the text) and by
SYS_STATUS, whose ``MAV_SYS_STATUS_PREARM_CHECK`` health bit says "an arming would be
accepted now": MAVSDK's ``telemetry.health().is_armable`` and QGroundControl's "Ready to
fly" read that bit.  PX4 sets it from its health report (``can_arm`` of the current mode),
in the health field only, and checks the throttle stick later, in Commander's arming; here
the bit also counts the throttle rule, so that it says what an arming gets, and is also
marked present and enabled (the MAVLink meaning of those fields; MAVSDK and QGroundControl
read only the health).

The throttle rule (:func:`arming_denied`, PX4 Commander's): with fresh sticks, STABILIZED
needs the throttle low (PX4's ``_is_throttle_low``: stick below -0.8 of -1..1, ``z < 0.1``),
ALTCTL refuses it above centre (``_is_throttle_above_center``: above +0.2, ``z > 0.6``).
Without sticks, or with lost ones, there is no throttle to check (PX4 skips the check when
the manual control signal is lost).  A forced arming skips it, not the attitude samples
(:func:`ahrs_refusal`: the law cannot run without them).
"""

from __future__ import annotations

from autopilot.core import FlightCore
from autopilot.manual import Sticks, sticks_fresh
from autopilot.modes import MainMode

THROTTLE_LOW_Z = 0.1
"""PX4 ``_is_throttle_low``: throttle stick below -0.8 of -1..1, i.e. ``z < 0.1``."""
THROTTLE_ABOVE_CENTRE_Z = 0.6
"""PX4 ``_is_throttle_above_center``: throttle stick above +0.2 of -1..1, i.e. ``z > 0.6``."""

NO_AHRS = "arming denied: no AHRS data"
"""The refusal without attitude samples (none yet, the watchdog's fault, no simulator)."""


def prearm_refusal(core: FlightCore) -> str | None:
    """The text an unforced arming gets now, or None when it would be accepted."""
    return ahrs_refusal(core) or arming_denied(core)


def ahrs_refusal(core: FlightCore) -> str | None:
    """The part of :func:`prearm_refusal` a forced arming does not skip (the law needs samples)."""
    st = core.state
    return NO_AHRS if not st.has_sample or st.fault_watchdog or not st.sim_connected else None


def fresh_sticks(core: FlightCore) -> Sticks | None:
    """The sticks if younger than ``COM_RC_LOSS_T``, else None."""
    st = core.state
    loss_s = float(core.params.value("COM_RC_LOSS_T"))
    return st.sticks if sticks_fresh(st.sticks_us, core.now_us, loss_s) else None


def arming_denied(core: FlightCore) -> str | None:
    """PX4's throttle rule for arming in a manual mode: the refusal text, or None."""
    sticks = fresh_sticks(core)
    if sticks is None:
        return None
    main = core.mode.main_mode
    if main is MainMode.STABILIZED and not sticks.z < THROTTLE_LOW_Z:
        return "Arming denied: high throttle"
    if main is MainMode.ALTCTL and sticks.z > THROTTLE_ABOVE_CENTRE_Z:
        return "Arming denied: throttle above center"
    return None
