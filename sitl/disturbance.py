"""External disturbances: torque (N m) and force (N) pulses, in body or world axes."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum

from autopilot import quaternion as quat

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
_HALF_US = 0.5e-6


class Frame(IntEnum):
    """Axes a disturbance is given in (values as in our MAVLink dialect)."""

    BODY = 0  # FRD
    WORLD = 1  # NED


@dataclass(frozen=True, slots=True)
class Disturbance:
    """A constant torque and force applied over ``[start_s, start_s + duration_s)``."""

    start_s: float
    duration_s: float
    torque_nm: Vec3 = ZERO3
    force_n: Vec3 = ZERO3
    frame: Frame = Frame.BODY

    def __post_init__(self) -> None:
        """Reject non-finite values and negative durations."""
        values = (self.start_s, self.duration_s, *self.torque_nm, *self.force_n)
        if len(self.torque_nm) != 3 or len(self.force_n) != 3:
            raise ValueError("torque_nm and force_n need 3 components")
        if not all(math.isfinite(v) for v in values):
            raise ValueError("disturbance values must be finite")
        if self.duration_s < 0.0:
            raise ValueError(f"disturbance duration must be >= 0, got {self.duration_s}")

    def active(self, t_s: float) -> bool:
        """True while the disturbance acts at time ``t_s``.

        Times are compared at MAVLink's resolution of a microsecond: a start given as the
        whole microseconds of a sample time (rounded either way) acts from that sample.
        """
        start = self.start_s - _HALF_US
        return start <= t_s < start + self.duration_s


def resultant(
    disturbances: Iterable[Disturbance], t_s: float, q: Sequence[float]
) -> tuple[Vec3, Vec3]:
    """Sum of the active disturbances at ``t_s``: (torque in body axes, force in NED axes)."""
    tx = ty = tz = fx = fy = fz = 0.0
    for d in disturbances:
        if not d.active(t_s):
            continue
        if d.frame is Frame.BODY:
            torque, force = d.torque_nm, quat.body_to_ned(q, d.force_n)
        else:
            torque, force = quat.ned_to_body(q, d.torque_nm), d.force_n
        tx, ty, tz = tx + torque[0], ty + torque[1], tz + torque[2]
        fx, fy, fz = fx + force[0], fy + force[1], fz + force[2]
    return (tx, ty, tz), (fx, fy, fz)
