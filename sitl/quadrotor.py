"""Quadrotor model, eqs. (32)-(42), with first-order motors.

    p_dot = v                                                        (32)
    v_dot = g e3 - (T / m) C(q)^T e3 + F_ext / m                      (33)
    q_dot = 1/2 Xi(q) omega                                          (34)
    J omega_dot = -omega x J omega - Gamma_G + Gamma + Gamma_ext      (35)
    tau s_i_dot = s_cmd_i - s_i                    (motor lag, not in the paper)

NED inertial frame (z down, ``g e3`` is gravity), FRD body frame, thrust along ``-z_b``.
``Gamma`` and ``T`` come from the rotor speeds through the mixer N of (42)
(:class:`airframe.mixer.QuadrotorGeometry`).  The gyroscopic couple (38) is that of the
rotors' angular momentum ``h = -J_r (s1 - s2 + s3 - s4) e3`` (front and rear spin
counter-clockwise seen from above, i.e. about ``-z_b``): ``-Gamma_G = -omega x h =
J_r (s1 - s2 + s3 - s4) (omega x e3)``.  The paper prints (38) with the opposite sign,
its ``z_b`` pointing up; either way ``omega^T Gamma_G = 0`` (45).  External disturbances
enter as a body torque ``Gamma_ext`` (N m) and a NED force ``F_ext`` (N).

State (17 components): ``[x, y, z, vx, vy, vz, q0, q1, q2, q3, w1, w2, w3, s1, s2, s3, s4]``
(m, m/s, -, rad/s, rotor speeds rad/s).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from airframe.vehicle import Vehicle
from sitl.rigid_body import RigidBody


class Quadrotor:
    """Right-hand side of the quadrotor model for one :class:`~airframe.vehicle.Vehicle`."""

    POS = slice(0, 3)
    VEL = slice(3, 6)
    Q = slice(6, 10)
    Q_START = 6
    OMEGA = slice(10, 13)
    ROTORS = slice(13, 17)
    SIZE = 17

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        self.body = RigidBody(vehicle.inertia_kg_m2)
        geo = vehicle.geometry
        # What derivative() needs, read with one attribute lookup (it runs 4 times a step).
        self._constants = (
            geo.arm_length_m * geo.thrust_coeff_n_s2,  # d b
            geo.drag_coeff_nm_s2,  # k
            vehicle.rotor_inertia_kg_m2,  # J_r
            geo.thrust_coeff_n_s2,  # b
            1.0 / vehicle.mass_kg,
            vehicle.gravity_m_s2,
            1.0 / vehicle.motor_time_constant_s,
            self.body.attitude_derivative,
        )

    def derivative(
        self,
        y: Sequence[Any],
        speed_cmd_rad_s: Sequence[Any],
        torque_ext_nm: Sequence[Any],
        force_ext_n: Sequence[Any],
    ) -> list[Any]:
        """Time derivative under rotor speed commands and external torque (body) and force (NED)."""
        _, _, _, vx, vy, vz, q0, q1, q2, q3, w1, w2, w3, s1, s2, s3, s4 = y
        c1, c2, c3, c4 = speed_cmd_rad_s
        te1, te2, te3 = torque_ext_nm
        fx, fy, fz = force_ext_n
        r1, r2, r3, r4 = s1 * s1, s2 * s2, s3 * s3, s4 * s4
        db, k, jr, b, inv_m, g, inv_tau, attitude_derivative = self._constants
        spin = jr * (s1 - s2 + s3 - s4)
        # Gamma (42) + Gamma_ext - Gamma_G, with omega x e3 = (w2, -w1, 0).
        t1 = db * (r2 - r4) + te1 + spin * w2
        t2 = db * (r1 - r3) + te2 - spin * w1
        t3 = k * (r1 - r2 + r3 - r4) + te3
        thrust_over_m = b * (r1 + r2 + r3 + r4) * inv_m
        return [
            vx,
            vy,
            vz,
            # -(T/m) C^T e3: the body z axis in NED is the third column of C^T.
            -thrust_over_m * 2.0 * (q1 * q3 + q0 * q2) + fx * inv_m,
            -thrust_over_m * 2.0 * (q2 * q3 - q0 * q1) + fy * inv_m,
            g - thrust_over_m * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) + fz * inv_m,
            # (34)-(35): q_dot and omega_dot, as for the rigid body.
            *attitude_derivative(q0, q1, q2, q3, w1, w2, w3, t1, t2, t3),
            (c1 - s1) * inv_tau,
            (c2 - s2) * inv_tau,
            (c3 - s3) * inv_tau,
            (c4 - s4) * inv_tau,
        ]

    def rotor_wrench(self, y: Sequence[float]) -> tuple[float, float, float, float]:
        """``(Gamma1, Gamma2, Gamma3, T)`` the rotors produce in state ``y`` (eq. (42))."""
        s = y[self.ROTORS]
        return self.vehicle.geometry.mix((s[0] ** 2, s[1] ** 2, s[2] ** 2, s[3] ** 2))
