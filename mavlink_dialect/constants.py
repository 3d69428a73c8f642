"""Protocol facts shared by every process: component ids, magic numbers, the SITL home.

- Component ids: the autopilot is ``MAV_COMP_ID_AUTOPILOT1`` (1); the simulator sends as
  ``MAV_COMP_ID_USER1`` (25); ground-station tools as system 255, component 190
  (``MAV_COMP_ID_MISSIONPLANNER``), as ground stations do.
- ``FORCE_ARM_DISARM_MAGIC``: param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces the
  (dis)arm, as PX4 and ArduPilot read it.
- The SITL home: PX4's default SITL home (Zurich: 47.397742 N, 8.545594 E, 488 m AMSL);
  HIL_STATE_QUATERNION ``alt`` is ``HOME_ALT_MM`` plus the height above ground.
"""

from __future__ import annotations

AUTOPILOT_COMPONENT_ID = 1
SIM_COMPONENT_ID = 25
SIM_RESET_ANGLES_DEG = (("roll", 180.0), ("pitch", 90.0), ("yaw", 180.0))
"""MAV_CMD_BA_SIM_RESET param1-3: the largest |angle| of each ZYX Euler angle (deg)."""
SIM_RESET_MAX_HEIGHT_M = 10_000.0
"""MAV_CMD_BA_SIM_RESET param7: the highest height (m); the ISA troposphere ends at 11 km."""


def sim_reset_reason(params: tuple[float, ...] | list[float]) -> str | None:
    """Why MAV_CMD_BA_SIM_RESET's angles or height (NaN: keep) cannot be, None if they can.

    The rates (param4-6) are checked by the simulator, which knows its gyro range.
    """
    for i, v in enumerate(params[:7]):
        if v in (float("inf"), float("-inf")):
            return f"param{i + 1} is infinite ({v})"
    for (name, top), v in zip(SIM_RESET_ANGLES_DEG, params[0:3], strict=False):
        if v == v and abs(v) > top:  # v == v: not NaN
            return f"{name} {v:g} deg outside +-{top:g} deg"
    height = params[6] if len(params) > 6 else float("nan")
    if height == height and not 0.0 <= height <= SIM_RESET_MAX_HEIGHT_M:
        return f"height {height:g} m outside 0..{SIM_RESET_MAX_HEIGHT_M:g} m"
    return None


HIL_LOCKSTEP_FLAG = 1
"""HIL_ACTUATOR_CONTROLS ``flags`` bit 0: the autopilot runs in lockstep (as PX4's
``HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP``)."""
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190
FORCE_ARM_DISARM_MAGIC = 21196.0
HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594
HOME_ALT_MM = 488_000


def height_above_home_m(alt_mm: int) -> float:
    """Height above the SITL home ground (m) from a HIL_STATE_QUATERNION ``alt`` (mm AMSL)."""
    return (alt_mm - HOME_ALT_MM) / 1000.0
