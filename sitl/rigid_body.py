"""Rigid-body attitude dynamics, eqs. (5)-(6).

    q_dot = 1/2 Xi(q) omega                      (5)
    J omega_dot = -omega x J omega + Gamma       (6)

State ``[q0, q1, q2, q3, w1, w2, w3]`` (quaternion body FRD to NED, body rates in rad/s);
``J`` is any symmetric positive-definite inertia matrix (kg m^2).  The components may be
floats or numpy arrays (a batch of vehicles).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # numpy is imported where an inertia is inverted, not by the import
    import numpy as np

Mat3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


class RigidBody:
    """Eqs. (5)-(6) for one inertia matrix; :meth:`derivative` is the right-hand side."""

    Q = slice(0, 4)
    OMEGA = slice(4, 7)
    SIZE = 7

    def __init__(self, inertia_kg_m2: Mat3 | np.ndarray) -> None:
        import numpy as np

        j = np.asarray(inertia_kg_m2, dtype=float)
        self.inertia_kg_m2 = j
        self._j = tuple(float(x) for x in j.ravel())
        self._jinv = tuple(float(x) for x in np.linalg.inv(j).ravel())
        self._diagonal = bool(np.count_nonzero(j - np.diag(np.diag(j))) == 0)
        self._diagonals = (*self._j[0::4], *self._jinv[0::4])  # J_ii, (J^-1)_ii

    def attitude_derivative(
        self, q0: Any, q1: Any, q2: Any, q3: Any, w1: Any, w2: Any, w3: Any, t1: Any, t2: Any,
        t3: Any,
    ) -> tuple[Any, Any, Any, Any, Any, Any, Any]:
        """``(q_dot, omega_dot)`` of eqs. (5)-(6) on components, torque in N m, body axes.

        ``q_dot = 1/2 Xi(q) omega`` is :func:`autopilot.quaternion.kinematics` written out:
        calling it costs about 0.15 us a call, 4 % of a quadrotor control step in process;
        ``omega_dot = J^-1 (-omega x J omega + torque)`` (rad/s^2).  Also the attitude part of
        :class:`sitl.quadrotor.Quadrotor`, eqs. (34)-(35).  It runs four times per RK4 step:
        one branch on the inertia's shape, the cross product written in each, is the fastest.
        """
        if self._diagonal:
            j1, j2, j3, i1, i2, i3 = self._diagonals
            h1, h2, h3 = j1 * w1, j2 * w2, j3 * w3
            r1 = t1 - (w2 * h3 - w3 * h2)
            r2 = t2 - (w3 * h1 - w1 * h3)
            r3 = t3 - (w1 * h2 - w2 * h1)
            a1, a2, a3 = i1 * r1, i2 * r2, i3 * r3
        else:
            j11, j12, j13, j21, j22, j23, j31, j32, j33 = self._j
            h1 = j11 * w1 + j12 * w2 + j13 * w3
            h2 = j21 * w1 + j22 * w2 + j23 * w3
            h3 = j31 * w1 + j32 * w2 + j33 * w3
            r1 = t1 - (w2 * h3 - w3 * h2)
            r2 = t2 - (w3 * h1 - w1 * h3)
            r3 = t3 - (w1 * h2 - w2 * h1)
            i11, i12, i13, i21, i22, i23, i31, i32, i33 = self._jinv
            a1 = i11 * r1 + i12 * r2 + i13 * r3
            a2 = i21 * r1 + i22 * r2 + i23 * r3
            a3 = i31 * r1 + i32 * r2 + i33 * r3
        return (
            -0.5 * (q1 * w1 + q2 * w2 + q3 * w3),
            0.5 * (q0 * w1 + q2 * w3 - q3 * w2),
            0.5 * (q0 * w2 + q3 * w1 - q1 * w3),
            0.5 * (q0 * w3 + q1 * w2 - q2 * w1),
            a1,
            a2,
            a3,
        )

    def derivative(self, y: Sequence[Any], torque_nm: Sequence[Any]) -> list[Any]:
        """Time derivative of the state under a body torque (N m)."""
        q0, q1, q2, q3, w1, w2, w3 = y
        t1, t2, t3 = torque_nm
        return [*self.attitude_derivative(q0, q1, q2, q3, w1, w2, w3, t1, t2, t3)]
