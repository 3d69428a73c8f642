"""Scenarios: what a flight starts from and what it is asked to do.

A scenario is data: initial state, duration, reference (a :class:`Reference` or a piecewise
:class:`~sitl.reference_profile.Profile`), disturbances and the sensor changes it needs.
:func:`sitl.simulation.simulate` flies it in process; the MAVLink ground station flies the
same data over the wire.  The five built-in scenarios (the three experiments of section 5
and the two corollaries) are scenario files shipped in ``sitl/scenario_library``
(:mod:`sitl.scenario_files`); :data:`SCENARIOS` loads them on first use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from autopilot import quaternion as quat
from sitl.disturbance import Disturbance
from sitl.reference_profile import Profile, Ramp, Segment, Sine

__all__ = ["Profile", "Ramp", "Reference", "Scenario", "Segment", "Sine"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Reference:
    """Attitude reference as ZYX Euler angles: ``offset + amplitude sin(2 pi t / period)``.

    A step or a constant is ``amplitude = 0``.  Angles in degrees, period in seconds.
    """

    offset_deg: Vec3 = (0.0, 0.0, 0.0)
    amplitude_deg: Vec3 = (0.0, 0.0, 0.0)
    period_s: float = math.inf
    start_s: float = 0.0

    def euler_deg(self, t_s: float) -> Vec3:
        """Reference roll, pitch, yaw (deg) at ``t_s``; zero before ``start_s``."""
        if t_s < self.start_s:
            return (0.0, 0.0, 0.0)
        phase = math.sin(2.0 * math.pi * (t_s - self.start_s) / self.period_s) \
            if math.isfinite(self.period_s) else 0.0
        o, a = self.offset_deg, self.amplitude_deg
        return (o[0] + a[0] * phase, o[1] + a[1] * phase, o[2] + a[2] * phase)

    def quaternion(self, t_s: float) -> quat.Quat:
        """Reference quaternion (body FRD to NED) at ``t_s``."""
        return quat.from_euler_deg(self.euler_deg(t_s))

    @property
    def is_identity(self) -> bool:
        """True when the reference is level with zero yaw at all times."""
        return self.offset_deg == (0.0, 0.0, 0.0) and self.amplitude_deg == (0.0, 0.0, 0.0)

    def thrust(self, t_s: float) -> float | None:
        """Always None: the paper's hover thrust ``T = m g``."""
        return None

    def hold_height(self, t_s: float) -> bool:
        """Always False: the thrust is not left to the vertical controller."""
        return False

    @property
    def constant_thrust(self) -> bool:
        """Always True: the thrust never changes."""
        return True


@dataclass(frozen=True, slots=True)
class Scenario:
    """One experiment: what the vehicle starts from and what it is asked to do."""

    name: str
    description: str
    duration_s: float
    init_euler_deg: Vec3 = (0.0, 0.0, 0.0)
    init_rates_deg_s: Vec3 = (0.0, 0.0, 0.0)
    reference: Reference | Profile = field(default_factory=Reference)
    disturbances: tuple[Disturbance, ...] = ()
    rate_range_deg_s: Vec3 | None = None
    """Rate-gyro range that replaces the vehicle's (Corollary 2), deg/s."""
    altitude_m: float = 10.0
    """Initial height above the ground (m): high enough for the run not to reach it."""
    test_stand: bool = False
    """The quadrotor on an attitude test rig: translation locked (quadrotor only)."""


def __getattr__(name: str) -> Any:
    """``SCENARIOS``: the built-in scenario files, loaded once on first use.

    Loaded lazily because :mod:`sitl.scenario_files` (the loader) imports this module.
    """
    if name == "SCENARIOS":
        from sitl.scenario_files import builtin_scenarios

        scenarios = builtin_scenarios()
        globals()["SCENARIOS"] = scenarios
        return scenarios
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


