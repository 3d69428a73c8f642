"""What an airframe can deliver, and the bounds of the inputs derived from it.

One home for the bounds that depend on the vehicle, used by the autopilot's parameter
table (:mod:`autopilot.param_table`), its BA_DISTURBANCE services and the simulator
(:func:`sitl.hil_messages.disturbance_from_message`).

- Deliverable torque per axis, eq. (43): ``d b s_max^2`` in roll and pitch (one rotor pair
  at full speed, the opposite one stopped), ``2 k s_max^2`` in yaw; 0.443, 0.443,
  0.154 N m for the paper's vehicle.  A torque bound Gamma_bar_i above it is meaningless
  (the mixer clips the demand).
- Maximum thrust ``4 b s_max^2`` (7.87 N for the paper's vehicle).
- Gyro range omega_bar_i (Corollary 2: rho_i must stay below it).
- Disturbances (BA_DISTURBANCE, SIM_TWIST_*) are bounded by
  :data:`DISTURBANCE_MULTIPLE` times the vehicle's capability: twice what the rotors can
  counter is enough to show saturation and loss of control (a disturbance above the
  deliverable torque cannot be rejected by any law), and a larger one describes no
  physical test (a 1e30 N m push only overflows the simulation).  Torque per axis against
  the deliverable torque of that axis; force by its norm against the maximum thrust.
- Duration at most :data:`MAX_DISTURBANCE_S`, longer than the endurance of a small
  quadrotor (ten minutes or so), so any flight-long test still fits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from airframe.vehicle import Vehicle

Vec3 = tuple[float, float, float]

DISTURBANCE_MULTIPLE = 2.0
"""A disturbance's torque (per axis) and force (norm) are at most this many times the
vehicle's deliverable torque and maximum thrust."""
MAX_DISTURBANCE_S = 600.0
"""Longest disturbance (s): longer than a small quadrotor's endurance."""


@dataclass(frozen=True, slots=True)
class Capability:
    """What one airframe can deliver (SI units).

    Attributes:
        torque_nm: deliverable torque per body axis at full rotor speed, eq. (43) (N m).
        max_thrust_n: thrust of the four rotors at full speed (N).
        rate_range_rad_s: gyro measurement range omega_bar_i per axis (rad/s).

    """

    torque_nm: Vec3
    max_thrust_n: float
    rate_range_rad_s: Vec3

    @classmethod
    def of(cls, vehicle: Vehicle) -> Capability:
        """The capability of ``vehicle`` (its rotors and its AHRS)."""
        g = vehicle.geometry
        w = vehicle.ahrs.rate_range_deg_s
        return cls(torque_nm=g.torque_bounds_nm(), max_thrust_n=g.max_thrust_n,
                   rate_range_rad_s=(math.radians(w[0]), math.radians(w[1]),
                                     math.radians(w[2])))

    @property
    def disturbance_torque_nm(self) -> Vec3:
        """Largest disturbance torque per axis (N m): the multiple of the deliverable one."""
        t = self.torque_nm
        return (DISTURBANCE_MULTIPLE * t[0], DISTURBANCE_MULTIPLE * t[1],
                DISTURBANCE_MULTIPLE * t[2])

    @property
    def disturbance_force_n(self) -> float:
        """Largest disturbance force norm (N): the multiple of the maximum thrust."""
        return DISTURBANCE_MULTIPLE * self.max_thrust_n

    def disturbance_reason(self, torque_nm: Sequence[float], force_n: Sequence[float],
                           duration_s: float) -> str | None:
        """Why a disturbance is refused (non-finite, negative, too long or too large), or None."""
        values = (duration_s, *torque_nm, *force_n)
        if len(torque_nm) != 3 or len(force_n) != 3:
            return "torque and force need 3 components each"
        if not all(math.isfinite(v) for v in values):
            return "non-finite value"
        if duration_s < 0.0:
            return f"duration {duration_s:g} s < 0"
        if duration_s > MAX_DISTURBANCE_S:
            return f"duration {duration_s:g} s > {MAX_DISTURBANCE_S:g} s"
        for axis, value, limit, own in zip("xyz", torque_nm, self.disturbance_torque_nm,
                                           self.torque_nm, strict=True):
            if abs(value) > limit:
                return (f"torque {axis} {value:g} N m beyond {limit:.3g} N m "
                        f"({DISTURBANCE_MULTIPLE:g} x the airframe's {own:.3g} N m)")
        norm = math.hypot(*force_n)
        if norm > self.disturbance_force_n:
            return (f"force {norm:g} N beyond {self.disturbance_force_n:.3g} N "
                    f"({DISTURBANCE_MULTIPLE:g} x the maximum thrust "
                    f"{self.max_thrust_n:.3g} N)")
        return None
