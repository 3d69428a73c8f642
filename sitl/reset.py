"""The simulator's side of ``MAV_CMD_BA_SIM_RESET`` (61001): which initial state it asks for.

Params 1-3 roll, pitch, yaw (deg, ZYX Euler), 4-6 body rates (deg/s), 7 the height above
the ground (m).  NaN keeps the value of the initial state in force (the serve options, or
the last reset's), so an all-NaN reset repeats the last start exactly.  Refused, with the
reason: an infinite value, ``|roll| > 180``, ``|pitch| > 90``, ``|yaw| > 180`` deg, a rate
beyond :data:`~mavlink_dialect.constants.SIM_RESET_MAX_RATE_DEG_S` (2000 deg/s: a vehicle
may start tumbling faster than its gyro measures, as in Corollary 2, and ``sitl serve
--init-rates-deg-s`` starts it so), a height outside ``0 .. MAX_HEIGHT_M``.
Pure: no I/O; :class:`sitl.sim_core.SimCore` applies it:

Refused with ``COMMAND_ACK`` DENIED and ``STATUSTEXT`` WARNING ``sim: reset rejected:
<reason>``.  Else simulated time advances by one period (nothing is integrated), the
vehicle is put in the new state (:meth:`~sitl.plant.Plant.reset`), the disturbances, the
failures and the last command are cleared, the hold until armed is engaged again, the AHRS
and barometer streams restart from the seed (a stored ``MAV_CMD_BA_SIM_SETUP`` first
brings in its seed, noise, test stand and rate range: :mod:`sitl.sim_setup`), and the
answer is ``COMMAND_ACK`` ACCEPTED with ``STATUSTEXT`` INFO ``sim: reset at t=... s to
...``; the new period's sample follows.  A flight after a reset thus repeats a flight
after a start, shifted in time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from mavlink_dialect.constants import (
    SIM_RESET_ANGLES_DEG,
    SIM_RESET_MAX_HEIGHT_M,
    SIM_RESET_MAX_RATE_DEG_S,
)

Vec3 = tuple[float, float, float]

MAX_HEIGHT_M = SIM_RESET_MAX_HEIGHT_M
MAX_RATE_DEG_S = SIM_RESET_MAX_RATE_DEG_S
_ANGLES = SIM_RESET_ANGLES_DEG
_RATES = ("roll rate", "pitch rate", "yaw rate")


@dataclass(frozen=True, slots=True)
class InitialState:
    """Where the vehicle starts: ZYX Euler angles (deg), body rates (deg/s), height (m)."""

    euler_deg: Vec3
    rates_deg_s: Vec3
    altitude_m: float

    def describe(self) -> str:
        """One line for the STATUSTEXT: ``roll -28.0 pitch 13.0 yaw -23.0 deg, ...``."""
        r, p, y = self.euler_deg
        w1, w2, w3 = self.rates_deg_s
        return (f"roll {r:.1f} pitch {p:.1f} yaw {y:.1f} deg, rates {w1:.1f} {w2:.1f} "
                f"{w3:.1f} deg/s, height {self.altitude_m:.1f} m")


def reset_request(params: Sequence[float], current: InitialState) -> InitialState | str:
    """The initial state the 7 params ask for (NaN: ``current``'s value), or why not."""
    if len(params) != 7:
        return f"7 params expected, got {len(params)}"
    values = [float(v) for v in params]
    for i, v in enumerate(values):
        if math.isinf(v):
            return f"param{i + 1} is {v}"
    old = (*current.euler_deg, *current.rates_deg_s, current.altitude_m)
    new = [o if math.isnan(v) else v for v, o in zip(values, old, strict=True)]
    for (name, top), v in zip(_ANGLES, new[0:3], strict=True):
        if abs(v) > top:
            return f"{name} {v:g} deg outside +-{top:g} deg"
    for name, v in zip(_RATES, new[3:6], strict=True):
        if abs(v) > MAX_RATE_DEG_S:
            return f"{name} {v:g} deg/s outside +-{MAX_RATE_DEG_S:g} deg/s"
    height = new[6]
    if not 0.0 <= height <= MAX_HEIGHT_M:
        return f"height {height:g} m outside 0..{MAX_HEIGHT_M:g} m"
    return InitialState((new[0], new[1], new[2]), (new[3], new[4], new[5]), height)
