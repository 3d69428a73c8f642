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
SIM_RESET_MAX_RATE_DEG_S = 2000.0
"""MAV_CMD_BA_SIM_RESET param4-6: the largest |body rate| (deg/s), checked by the
simulator.  A start may be beyond the gyro's range (Corollary 2 starts at 400 deg/s on a
250 deg/s gyro, as ``sitl serve --init-rates-deg-s`` may); 2000 deg/s (5.6 turns a
second) is five times that tumble and nearly ten times the paper's slew limits."""


def sim_reset_reason(params: tuple[float, ...] | list[float]) -> str | None:
    """Why MAV_CMD_BA_SIM_RESET's angles or height (NaN: keep) cannot be, None if they can.

    The rates (param4-6) are checked by the simulator (:mod:`sitl.reset`).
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


SIM_SETUP_SEED_BITS = 24
"""MAV_CMD_BA_SIM_SETUP param1-2: each half of the seed has this many bits (a float32
holds every integer below 2**24 exactly); seeds are 0 <= seed < 2**48."""
SIM_SETUP_RATE_RANGE_DEG_S = (10.0, 5000.0)
"""MAV_CMD_BA_SIM_SETUP param5-7: a rate-gyro range (deg/s) is 0 (the vehicle's own) or in
this span, the vehicle file's rule for ``ahrs.rate_range_deg_s`` (MEMS gyros measure +-10
to +-4000 deg/s)."""
_SETUP_FLAGS = ((2, "noise"), (3, "test stand"))


def seed_params(seed: int) -> tuple[float, float]:
    """MAV_CMD_BA_SIM_SETUP param1-2 of ``seed`` (0 <= seed < 2**48): low and high 24 bits."""
    if not 0 <= seed < 1 << (2 * SIM_SETUP_SEED_BITS):
        raise ValueError(f"seed must be 0 <= seed < 2**48, got {seed}")
    mask = (1 << SIM_SETUP_SEED_BITS) - 1
    return float(seed & mask), float(seed >> SIM_SETUP_SEED_BITS)


def seed_of(low: float, high: float) -> int:
    """The seed of MAV_CMD_BA_SIM_SETUP param1-2 (checked by :func:`sim_setup_reason`)."""
    return int(low) + (int(high) << SIM_SETUP_SEED_BITS)


def sim_setup_reason(params: tuple[float, ...] | list[float]) -> str | None:
    """Why MAV_CMD_BA_SIM_SETUP's params (NaN: keep) cannot be, None if they can.

    Whether the model has a test stand is the simulator's to check.
    """
    if len(params) != 7:
        return f"7 params expected, got {len(params)}"
    top = float(1 << SIM_SETUP_SEED_BITS)
    for i in (0, 1):
        v = params[i]
        if v == v and not (0.0 <= v < top and v == int(v)):
            return f"param{i + 1} (seed {'low' if i == 0 else 'high'} 24 bits) must be an " \
                f"integer 0..{int(top) - 1}, got {v:g}"
    for i, name in _SETUP_FLAGS:
        v = params[i]
        if v == v and v not in (0.0, 1.0):
            return f"param{i + 1} ({name}) must be 0 (off) or 1 (on), got {v:g}"
    low, high = SIM_SETUP_RATE_RANGE_DEG_S
    for i, axis in zip((4, 5, 6), ("roll", "pitch", "yaw"), strict=True):
        v = params[i]
        if v == v and v != 0.0 and not low <= v <= high:
            return f"param{i + 1} ({axis} rate-gyro range) must be 0 (the vehicle's own) or " \
                f"{low:g}..{high:g} deg/s, got {v:g}"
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
