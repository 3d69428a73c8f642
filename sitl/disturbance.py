"""External disturbances: torque (N m) and force (N) pulses, in body or world axes.

A ``BA_DISTURBANCE`` gives its start in one of two time bases (:class:`TimeBase`): simulated
time, or time after the release (:class:`AfterRelease`, scheduled by :meth:`AfterRelease.at`
once the simulator knows its release time).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from enum import IntEnum

from autopilot import quaternion as quat

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
HALF_US_S = 0.5e-6
"""Times are compared at MAVLink's microsecond: a start acts from this much before it (s)."""


class Frame(IntEnum):
    """Axes a disturbance is given in (values as in our MAVLink dialect)."""

    BODY = 0  # FRD
    WORLD = 1  # NED


class TimeBase(IntEnum):
    """What a disturbance's start counts from (values as in our MAVLink dialect)."""

    SIMULATION = 0  # simulated time since the simulation start
    RELEASE = 1  # time after the release: the start of the first period flown armed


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
        start = self.start_s - HALF_US_S
        return start <= t_s < start + self.duration_s

    def periods(self, period_s: float) -> range:
        """The periods ``j >= 0`` it acts in on the grid ``t = j period_s``, as :meth:`active`.

        ``j period_s`` computed as the plant computes its time, so that a run from ``t = 0``
        (``sitl simulate``) applies it in exactly these.
        """
        start = self.start_s - HALF_US_S
        first = _first_period(start, period_s)
        return range(first, max(first, _first_period(start + self.duration_s, period_s)))


def _first_period(t_s: float, period_s: float) -> int:
    """The first ``j >= 0`` with ``j period_s >= t_s``, in floating point as written."""
    j = max(0, math.ceil(t_s / period_s))
    while j > 0 and (j - 1) * period_s >= t_s:
        j -= 1
    while j * period_s < t_s:
        j += 1
    return j


@dataclass(frozen=True, slots=True)
class AfterRelease:
    """A disturbance whose ``start_s`` counts from the release (s after it; 0: at it)."""

    disturbance: Disturbance

    def at(self, release_s: float) -> Disturbance:
        """The disturbance on simulated time, for a release at ``release_s`` (s).

        ``release_s + start_s``: for a release on the grid, ``k0 T``, and a start of whole
        microseconds it acts from period ``k0 + j`` with the same ``j`` whatever ``k0``
        (:meth:`Disturbance.active` compares ``j T`` with ``start_s`` less half a
        microsecond): :func:`sitl.hil_messages.release_timing` sends ``j T`` rounded down,
        half a microsecond from either side of that comparison, far more than the sum's
        rounding.
        """
        d = self.disturbance
        return replace(d, start_s=release_s + d.start_s)


class Schedule:
    """A simulator's disturbances: ``active`` on simulated time, ``waiting`` for the release."""

    def __init__(self) -> None:
        self.active: list[Disturbance] = []
        self.waiting: list[AfterRelease] = []

    def add(self, d: Disturbance | AfterRelease, release_s: float | None) -> str:
        """Schedule ``d``, after the release at ``release_s`` (s; None: it waits); says when."""
        if isinstance(d, AfterRelease):
            if release_s is None:
                self.waiting.append(d)
                w = d.disturbance
                return f"at release + {w.start_s:.3f} s for {w.duration_s:.3f} s"
            d = d.at(release_s)
        self.active.append(d)
        return f"at t={d.start_s:.3f} s for {d.duration_s:.3f} s"

    def release(self, t_s: float) -> list[str]:
        """The release at ``t_s`` (s): the waiting ones scheduled; says when each acts."""
        waiting, self.waiting = self.waiting, []
        return [self.add(d, t_s) for d in waiting]

    def expire(self, now_s: float) -> None:
        """Drop those that have ended by ``now_s`` (s)."""
        self.active = [d for d in self.active if now_s < d.start_s + d.duration_s]

    def clear(self) -> None:
        """Drop every one, active or waiting (a reset)."""
        self.active, self.waiting = [], []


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
