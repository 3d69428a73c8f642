"""Piecewise reference profiles: the ``[[reference]]`` entries of a scenario file.

A :class:`Profile` is a list of :class:`Segment` sorted by ``at_s``.  Each segment
replaces, from ``at_s`` on, the axes it names (roll, pitch, yaw); the axes it does not name
continue unchanged.  An axis is set to

* a number: a step to that angle (deg), held;
* :class:`Sine`: ``offset + amplitude sin(2 pi (t - at_s) / period_s)`` (deg, phase 0 at
  ``at_s``);
* :class:`Ramp`: a straight line from the value the axis had at ``at_s`` to ``to_deg`` over
  ``ramp_s``, then held.

Before the first segment the reference is level with zero yaw.  The collective thrust works
the same way: a segment may name ``thrust`` (0..1 of the rotors' full thrust) or
``hold_height`` (True: the vertical controller holds the height, the thrust is ignored;
False: back to the hover thrust), which persists until a later segment names one of them.
Before any, and by default, the thrust is the paper's hover thrust ``T = m g`` (None).

Times are compared at MAVLink's resolution of a microsecond (as
:meth:`sitl.disturbance.Disturbance.active`): a segment at ``at_s = 2`` applies from the
sample at ``t_k = 152 T`` even when ``k T`` rounds a hair below 2 s.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field

from autopilot import quaternion as quat

Vec3 = tuple[float, float, float]
_HALF_US = 0.5e-6
AXES = ("roll_deg", "pitch_deg", "yaw_deg")


@dataclass(frozen=True, slots=True)
class Sine:
    """``offset_deg + amplitude_deg sin(2 pi (t - at_s) / period_s)``."""

    offset_deg: float
    amplitude_deg: float
    period_s: float


@dataclass(frozen=True, slots=True)
class Ramp:
    """From the axis's value at ``at_s`` to ``to_deg`` over ``ramp_s`` seconds, then held."""

    to_deg: float
    ramp_s: float


AxisValue = float | Sine | Ramp


@dataclass(frozen=True, slots=True)
class Segment:
    """One ``[[reference]]`` entry; None = the entry does not name that axis or thrust."""

    at_s: float
    roll_deg: AxisValue | None = None
    pitch_deg: AxisValue | None = None
    yaw_deg: AxisValue | None = None
    thrust: float | None = None
    hold_height: bool | None = None

    def __post_init__(self) -> None:
        """Reject what cannot be flown (the file parser names the key before this)."""
        if not (math.isfinite(self.at_s) and self.at_s >= 0.0):
            raise ValueError(f"at_s must be >= 0, got {self.at_s}")
        if self.thrust is not None and self.hold_height is not None:
            raise ValueError("thrust and hold_height exclude each other in one segment")
        if self.thrust is not None and not 0.0 <= self.thrust <= 1.0:
            raise ValueError(f"thrust must be within 0..1, got {self.thrust}")
        for value in (self.roll_deg, self.pitch_deg, self.yaw_deg):
            if isinstance(value, Sine) and not (value.period_s > 0.0
                                                and math.isfinite(value.period_s)):
                raise ValueError(f"period_s must be > 0, got {value.period_s}")
            if isinstance(value, Ramp) and not (value.ramp_s > 0.0
                                                and math.isfinite(value.ramp_s)):
                raise ValueError(f"ramp_s must be > 0, got {value.ramp_s}")

    def axis(self, i: int) -> AxisValue | None:
        """What the segment sets axis ``i`` (0 roll, 1 pitch, 2 yaw) to."""
        return (self.roll_deg, self.pitch_deg, self.yaw_deg)[i]


# One axis piece: (start, value, the axis's value at the start: a ramp's origin).
_Piece = tuple[float, AxisValue, float]


def _piece_value(piece: _Piece, t_s: float) -> float:
    start, value, origin = piece
    if isinstance(value, Sine):
        return value.offset_deg + value.amplitude_deg * math.sin(
            2.0 * math.pi * (t_s - start) / value.period_s)
    if isinstance(value, Ramp):
        frac = min(max((t_s - start) / value.ramp_s, 0.0), 1.0)
        return origin + (value.to_deg - origin) * frac
    return float(value)


def _is_zero(piece: _Piece) -> bool:
    _, value, origin = piece
    if isinstance(value, Sine):
        return value.offset_deg == 0.0 and value.amplitude_deg == 0.0
    if isinstance(value, Ramp):
        return value.to_deg == 0.0 and origin == 0.0
    return value == 0.0


@dataclass(frozen=True, slots=True)
class Profile:
    """The piecewise reference of the module docstring; ``segments`` sorted by ``at_s``."""

    segments: tuple[Segment, ...]
    _axes: tuple[tuple[list[float], list[_Piece]], ...] = field(
        init=False, repr=False, compare=False)
    _thrust_times: list[float] = field(init=False, repr=False, compare=False)
    _thrust_states: list[tuple[float | None, bool]] = field(init=False, repr=False,
                                                            compare=False)

    def __post_init__(self) -> None:
        """Precompute each axis's pieces (with the ramps' origins) and the thrust steps."""
        segs = self.segments
        if any(b.at_s < a.at_s for a, b in zip(segs, segs[1:], strict=False)):
            raise ValueError("reference segments must be sorted by at_s")
        axes = []
        for i in range(3):
            times: list[float] = []
            pieces: list[_Piece] = []
            for s in segs:
                value = s.axis(i)
                if value is None:
                    continue
                origin = _piece_value(pieces[-1], s.at_s) if pieces else 0.0
                times.append(s.at_s - _HALF_US)
                pieces.append((s.at_s, value, origin))
            axes.append((times, pieces))
        object.__setattr__(self, "_axes", tuple(axes))
        t_times: list[float] = []
        t_states: list[tuple[float | None, bool]] = []
        for s in segs:
            if s.thrust is not None:
                state: tuple[float | None, bool] = (s.thrust, False)
            elif s.hold_height is not None:
                state = (None, s.hold_height)
            else:
                continue
            t_times.append(s.at_s - _HALF_US)
            t_states.append(state)
        object.__setattr__(self, "_thrust_times", t_times)
        object.__setattr__(self, "_thrust_states", t_states)

    def _axis_deg(self, i: int, t_s: float) -> float:
        times, pieces = self._axes[i]
        j = bisect_right(times, t_s) - 1
        return 0.0 if j < 0 else _piece_value(pieces[j], t_s)

    def euler_deg(self, t_s: float) -> Vec3:
        """Reference roll, pitch, yaw (ZYX, deg) at ``t_s``."""
        return (self._axis_deg(0, t_s), self._axis_deg(1, t_s), self._axis_deg(2, t_s))

    def quaternion(self, t_s: float) -> quat.Quat:
        """Reference quaternion (body FRD to NED) at ``t_s``."""
        return quat.from_euler_deg(self.euler_deg(t_s))

    @property
    def is_identity(self) -> bool:
        """True when the reference is level with zero yaw at all times."""
        return all(_is_zero(p) for _, pieces in self._axes for p in pieces)

    def _thrust_state(self, t_s: float) -> tuple[float | None, bool]:
        j = bisect_right(self._thrust_times, t_s) - 1
        return (None, False) if j < 0 else self._thrust_states[j]

    def thrust(self, t_s: float) -> float | None:
        """Collective thrust (0..1) asked at ``t_s``; None = the hover thrust ``m g``."""
        return self._thrust_state(t_s)[0]

    def hold_height(self, t_s: float) -> bool:
        """True while the vertical controller holds the height (the thrust is ignored)."""
        return self._thrust_state(t_s)[1]

    @property
    def constant_thrust(self) -> bool:
        """True when :meth:`thrust` and :meth:`hold_height` never change."""
        states = list(self._thrust_states)
        if not (self._thrust_times and self._thrust_times[0] <= 0.0):
            states.insert(0, (None, False))
        return all(s == states[0] for s in states)

    @property
    def change_times_s(self) -> tuple[float, ...]:
        """The ``at_s`` of every segment (where the reference or the thrust may jump)."""
        return tuple(s.at_s for s in self.segments)
