"""The quadrotor mixer N of eq. (42), its inverse and the allocation policy.

Rotor numbering and spin (section 4.2, FRD body axes): rotor 1 front (+x), 2 left (-y),
3 rear (-x), 4 right (+y), each at distance d from the centre of mass; front and rear spin
counter-clockwise seen from above.  With ``sr = [s1^2, s2^2, s3^2, s4^2]`` (rad^2/s^2):

    [Gamma1]   [ 0   db   0  -db] [s1^2]
    [Gamma2] = [db    0 -db    0] [s2^2]        (42)
    [Gamma3]   [ k   -k   k   -k] [s3^2]
    [  T   ]   [ b    b   b    b] [s4^2]

(Gamma1 = d (f2 - f4) (39), Gamma2 = d (f1 - f3) (40), Gamma3 = Q1 - Q2 + Q3 - Q4 (41),
T = sum f_i (37), ``f_i = b s_i^2``, ``Q_i = k s_i^2`` (36)).

Allocation policy, for when a torque and thrust demand does not fit ``0 <= s_i <= s_max``
(the same priorities as PX4's multicopter mixer without air-mode):

1. roll and pitch first: each of Gamma1, Gamma2 is clipped to ``+-d b s_max^2`` (one rotor
   pair at full speed, its opposite stopped);
2. then thrust: the collective ``T / 4b`` per rotor is moved (up or down) only as far as
   needed for the roll and pitch differentials, with some yaw between zero and the
   demand, to fit;
3. yaw last: Gamma3 is brought towards zero until every rotor is within its range.

A demand that fits is reproduced exactly.

Motor commands on the wire are normalised speeds ``u_i = s_i / s_max`` in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


class Allocation(NamedTuple):
    """Result of :meth:`QuadrotorGeometry.allocate`.

    ``speeds_sq`` are the rotor speeds squared (rad^2/s^2), ``gamma_nm`` and ``thrust_n`` what
    they produce, ``limited`` True when the demand had to be changed to fit.
    """

    speeds_sq: Vec4
    gamma_nm: Vec3
    thrust_n: float
    limited: bool


@dataclass(frozen=True, slots=True)
class QuadrotorGeometry:
    """Rotor geometry and aerodynamic coefficients of eqs. (36)-(42).

    Attributes:
        arm_length_m: d, distance from a rotor to the centre of mass (m).
        thrust_coeff_n_s2: b, thrust per rotor speed squared (N s^2/rad^2).
        drag_coeff_nm_s2: k, reactive torque per rotor speed squared (N m s^2/rad^2).
        max_speed_rad_s: s_max, the rotor speed at full voltage (rad/s).

    """

    arm_length_m: float
    thrust_coeff_n_s2: float
    drag_coeff_nm_s2: float
    max_speed_rad_s: float

    def __post_init__(self) -> None:
        """Reject non-positive or non-finite coefficients."""
        for name in ("arm_length_m", "thrust_coeff_n_s2", "drag_coeff_nm_s2", "max_speed_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value}")

    def mix(self, speeds_sq: Vec4) -> tuple[float, float, float, float]:
        """Forward mixer N of eq. (42): ``(Gamma1, Gamma2, Gamma3, T)`` from ``s_i^2``."""
        s1, s2, s3, s4 = speeds_sq
        db = self.arm_length_m * self.thrust_coeff_n_s2
        return (
            db * (s2 - s4),
            db * (s1 - s3),
            self.drag_coeff_nm_s2 * (s1 - s2 + s3 - s4),
            self.thrust_coeff_n_s2 * (s1 + s2 + s3 + s4),
        )

    def torque_bounds_nm(self) -> Vec3:
        """Largest torque per axis with every other demand free, as eq. (43) computes it."""
        smax_sq = self.max_speed_rad_s**2
        db = self.arm_length_m * self.thrust_coeff_n_s2
        return (db * smax_sq, db * smax_sq, 2.0 * self.drag_coeff_nm_s2 * smax_sq)

    @property
    def max_thrust_n(self) -> float:
        """Thrust of the four rotors at full speed (N): ``4 b s_max^2``."""
        return 4.0 * self.thrust_coeff_n_s2 * self.max_speed_rad_s**2

    def hover_speed_rad_s(self, thrust_n: float) -> float:
        """Rotor speed at which four equal rotors give ``thrust_n``."""
        return math.sqrt(max(thrust_n, 0.0) / (4.0 * self.thrust_coeff_n_s2))

    def allocate(self, gamma_nm: Vec3, thrust_n: float) -> Allocation:
        """Inverse of (42) with the policy of the module docstring."""
        b = self.thrust_coeff_n_s2
        db = self.arm_length_m * b
        k4 = 4.0 * self.drag_coeff_nm_s2
        top = self.max_speed_rad_s**2
        g1, g2, g3 = gamma_nm
        if not (math.isfinite(g1) and math.isfinite(g2) and math.isfinite(g3)
                and math.isfinite(thrust_n)):
            return Allocation((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, True)
        # 1. roll/pitch differentials (half the pair spread), clipped to the pair's range.
        a1 = g1 / (2.0 * db)
        a2 = g2 / (2.0 * db)
        half = 0.5 * top
        limited = False
        if abs(a1) > half:
            a1, limited = math.copysign(half, a1), True
        if abs(a2) > half:
            a2, limited = math.copysign(half, a2), True
        # 2. collective c and yaw offset y (+y on rotors 1, 3, -y on 2, 4); with the
        # differentials p = |a2| (rotors 1, 3) and r = |a1| (rotors 2, 4), rotor i fits iff
        #   max(p - c, c + r - top) <= y <= min(top - c - p, c - r).
        c_want = max(thrust_n, 0.0) / (4.0 * b)
        y_want = g3 / k4
        p, r = abs(a2), abs(a1)

        def y_range(c: float) -> tuple[float, float]:
            return max(p - c, c + r - top), min(top - c - p, c - r)

        lo, hi = y_range(c_want)
        # Rounding of the inverse, relative to the values involved: a demand that fits is
        # taken as is (an absolute 1e-12 * top took a 1e-13 N m pitch with no thrust as
        # fitting, then clipped one rotor: half the pitch and a spurious yaw).
        eps = max(1e-12 * max(c_want, p, r, abs(y_want)), 1e-300)  # 1e-300: subnormals
        if lo - eps <= y_want <= hi + eps:
            c, y = c_want, y_want
        else:
            limited = True
            # Thrust before yaw: the collective nearest the demand for which some yaw
            # between 0 and the demand fits.  c fits with y iff L(y) <= c <= U(y), with
            # L(y) = max(p - y, r + y) and U(y) = top - max(p + y, r - y); over the segment
            # their extremes are at its ends or at their kinks y = +-(p - r) / 2.
            seg = (min(0.0, y_want), max(0.0, y_want))

            def points(kink: float) -> list[float]:
                return [*seg, kink] if seg[0] < kink < seg[1] else list(seg)

            c_lo = min(max(p - y, r + y) for y in points(0.5 * (p - r)))
            c_hi = max(top - max(p + y, r - y) for y in points(0.5 * (r - p)))
            c = min(max(c_want, c_lo), c_hi)
            # Yaw last: the offset nearest the demand that fits with this collective.
            lo, hi = y_range(c)
            y = min(max(y_want, lo), hi)
        base = (c + a2, c + a1, c - a2, c - a1)
        sr = (
            min(max(base[0] + y, 0.0), top),
            min(max(base[1] - y, 0.0), top),
            min(max(base[2] + y, 0.0), top),
            min(max(base[3] - y, 0.0), top),
        )
        t1, t2, t3, thrust = self.mix(sr)
        return Allocation(sr, (t1, t2, t3), thrust, limited)

    def commands_from_speeds_sq(self, speeds_sq: Vec4) -> Vec4:
        """Normalised motor commands ``u_i = s_i / s_max`` in [0, 1]."""
        inv = 1.0 / self.max_speed_rad_s
        s1, s2, s3, s4 = speeds_sq
        return (math.sqrt(s1) * inv, math.sqrt(s2) * inv, math.sqrt(s3) * inv,
                math.sqrt(s4) * inv)

    def speeds_from_commands(self, commands: Vec4) -> Vec4:
        """Commanded rotor speeds (rad/s) of normalised commands, clipped to [0, 1]."""
        smax = self.max_speed_rad_s
        return tuple(  # type: ignore[return-value]
            smax * (u if 0.0 <= u <= 1.0 else (0.0 if not u > 0.0 else 1.0)) for u in commands
        )
