"""Built-in scenarios: the three experiments of section 5 and the two corollaries.

A scenario is data: initial state, duration, reference profile, disturbances and the
sensor changes it needs.  :func:`sitl.simulation.simulate` flies it in process; the MAVLink
ground station flies the same data over the wire.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot import quaternion as quat
from sitl.disturbance import Disturbance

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


@dataclass(frozen=True, slots=True)
class Scenario:
    """One experiment: what the vehicle starts from and what it is asked to do."""

    name: str
    description: str
    duration_s: float
    init_euler_deg: Vec3 = (0.0, 0.0, 0.0)
    init_rates_deg_s: Vec3 = (0.0, 0.0, 0.0)
    reference: Reference = field(default_factory=Reference)
    disturbances: tuple[Disturbance, ...] = ()
    rate_range_deg_s: Vec3 | None = None
    """Rate-gyro range that replaces the vehicle's (Corollary 2), deg/s."""
    altitude_m: float = 10.0
    """Initial height above the ground (m): high enough for the run not to reach it."""


def _paper_disturbances() -> tuple[Disturbance, ...]:
    """Section 5.2: pulses along each axis, both signs, after the vehicle has settled.

    Roll and pitch pulses of 0.05 N m and yaw pulses of 0.3 N m, 0.25 s each, every 4 s
    from t = 5 s: roll and pitch swing about 22 deg as in Figure 6, and the yaw pulses
    drive Gamma3 to its 0.15 N m bound, as in Figure 8.
    """
    pulses = [
        (0.05, 0.0, 0.0), (-0.05, 0.0, 0.0),
        (0.0, 0.05, 0.0), (0.0, -0.05, 0.0),
        (0.0, 0.0, 0.3), (0.0, 0.0, -0.3),
    ]
    return tuple(
        Disturbance(start_s=5.0 + 4.0 * i, duration_s=0.25, torque_nm=torque)
        for i, torque in enumerate(pulses)
    )


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            name="paper-stabilization",
            description="Section 5.1: stabilise from roll -28, pitch 13, yaw -23 deg (Figs. 3-5).",
            duration_s=5.0,
            init_euler_deg=(-28.0, 13.0, -23.0),
        ),
        Scenario(
            name="paper-disturbance",
            description="Section 5.2: torque pulses on each axis, both signs, after "
            "stabilisation; the yaw torque reaches its bound (Figs. 6-8).",
            duration_s=30.0,
            init_euler_deg=(-28.0, 13.0, -23.0),
            disturbances=_paper_disturbances(),
            altitude_m=100.0,  # the pulses cost about 64 m of height at hover thrust
        ),
        Scenario(
            name="paper-tracking",
            description="Section 5.3: yaw reference 9 + 9 sin(pi t / 15) deg (Fig. 9).",
            duration_s=60.0,
            reference=Reference(offset_deg=(0.0, 0.0, 9.0), amplitude_deg=(0.0, 0.0, 9.0),
                                period_s=30.0),
        ),
        Scenario(
            name="gyro-saturation",
            description="Corollary 2: initial rates of 400, -400, 300 deg/s beyond a 250 deg/s "
            "rate-gyro range (rho_i below the range); the loop still converges.",
            duration_s=8.0,
            init_euler_deg=(-28.0, 13.0, -23.0),
            init_rates_deg_s=(400.0, -400.0, 300.0),
            rate_range_deg_s=(250.0, 250.0, 250.0),
            altitude_m=50.0,  # the tumble costs about 33 m of height
        ),
        Scenario(
            name="slew-limit",
            description="Corollary 1: rates start at 90 % of rho_i, away from the target; "
            "they stay within |omega_i| <= rho_i.",
            duration_s=6.0,
            init_euler_deg=(-28.0, 13.0, -23.0),
            init_rates_deg_s=(-0.9 * math.degrees(4.2), 0.9 * math.degrees(4.2),
                              -0.9 * math.degrees(1.74)),
            altitude_m=60.0,  # about 45 m of height are lost
        ),
    )
}
