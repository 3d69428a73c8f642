"""The land detector: EXTENDED_SYS_STATE's ``landed_state`` from the estimates (pure).

After PX4's multicopter land detector (``MulticopterLandDetector``), reduced to what this
vehicle knows (a baro height and climb rate, the commanded thrust, arming):

- *ground evidence*: disarmed, or armed with a low thrust (below ``MPC_THR_MIN +
  LOW_THRUST_FRACTION (MPC_THR_HOVER - MPC_THR_MIN)``, PX4's ``LNDMC_LOW_T_THR`` 0.3), and
  ``|climb| < Z_VEL_MAX_M_S`` (PX4's ``LNDMC_Z_VEL_MAX`` 0.25 m/s, raised to 0.5 for the
  baro-only climb estimate).  Held for ``TRIGGER_S`` (PX4's ``LNDMC_TRIG_TIME`` 1 s):
  ``ON_GROUND``.  A disarmed vehicle held still is on the ground for PX4 too.
- from ``ON_GROUND``: armed without the ground evidence (thrust up) -> ``TAKEOFF``, which
  becomes ``IN_AIR`` ``TAKEOFF_HEIGHT_M`` above the height it left, or after
  ``TAKEOFF_TIMEOUT_S`` without ground evidence (a vehicle released in the air by SITL's
  hold, or after a reset, hovers without climbing).
- ``IN_AIR`` while descending in a landing (the stick-loss descent): ``LANDING``.
- no height estimate: ``UNDEFINED`` (nothing to decide from).
"""

from __future__ import annotations

from dataclasses import dataclass

from mavlink_dialect import mavlink

Z_VEL_MAX_M_S = 0.5
TRIGGER_S = 1.0
LOW_THRUST_FRACTION = 0.3
TAKEOFF_HEIGHT_M = 1.0
TAKEOFF_TIMEOUT_S = 3.0

UNDEFINED = mavlink.MAV_LANDED_STATE_UNDEFINED
ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
LANDING = mavlink.MAV_LANDED_STATE_LANDING


@dataclass(frozen=True, slots=True)
class LandDetector:
    """The detector's state: the landed state, since when the ground evidence holds."""

    state: int = UNDEFINED
    evidence_since_us: int | None = None
    ground_height_m: float = 0.0
    takeoff_since_us: int = 0

    def update(self, now_us: int, *, valid: bool, armed: bool, thrust: float,
               height_m: float, climb_m_s: float, thr_min: float, hover_thrust: float,
               landing: bool) -> LandDetector:
        """The detector after one step (times in us)."""
        if not valid:
            return LandDetector()
        low = thr_min + LOW_THRUST_FRACTION * (hover_thrust - thr_min)
        evidence = abs(climb_m_s) < Z_VEL_MAX_M_S and (not armed or thrust < low)
        since = None if not evidence else (
            now_us if self.evidence_since_us is None else self.evidence_since_us)
        state, ground, takeoff_us = self.state, self.ground_height_m, self.takeoff_since_us
        if since is not None and now_us - since >= TRIGGER_S * 1e6:
            state, ground = ON_GROUND, height_m
        elif state == UNDEFINED and not evidence:
            state = IN_AIR
        elif state == ON_GROUND and armed and not evidence:
            state, takeoff_us = TAKEOFF, now_us
        if state == TAKEOFF and (height_m - ground >= TAKEOFF_HEIGHT_M
                                 or now_us - takeoff_us >= TAKEOFF_TIMEOUT_S * 1e6):
            state = IN_AIR
        if state in (IN_AIR, LANDING):
            state = LANDING if landing and climb_m_s < 0.0 else IN_AIR
        return LandDetector(state, since, ground, takeoff_us)
