"""Unit-quaternion maths of section 2.1 of the paper, scalar first.

Convention (as PX4 and MAVLink's ``q1..q4``): ``q = [q0, q1, q2, q3]`` is the Hamilton
quaternion of the rotation from the body frame B (FRD) to the inertial frame N (NED), so
a body vector is expressed in NED as ``q (x) v (x) q*``.  The paper's matrix (3)

    C(q) = (q0^2 - q.q) I3 + 2 (q q^T - q0 [q x])

is then the transpose of that rotation: it maps NED coordinates into body coordinates,
``v_B = C(q) v_N``.  The kinematics (5) are ``q_dot = 1/2 Xi(q) omega = 1/2 q (x) [0, omega]``
with ``omega`` the body rates (rad/s, FRD).

The paper takes the product ``(x)`` of eq. (7) from Shuster (1993), whose order is the
reverse of Hamilton's.  Its error quaternion ``qe = q (x) qd^-1`` is therefore, in the
Hamilton product used here, ``qe = qd* (x) q``: the attitude of the body relative to the
desired frame, with ``C(qe) = C(q) C(qd)^T`` (checked in the tests).  Its vector part is
expressed in body axes, which is what the Lyapunov argument of Theorem 1 needs.

The arithmetic functions take sequences of components and use only ``+ - *``, so they
accept plain floats (the 76 Hz loop) and numpy arrays of N components alike (the batch
law); ``*_batch`` wrappers take ``(N, 4)`` / ``(N, 3)`` arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:  # numpy is imported by the array functions only (not by the 76 Hz loop)
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

S = TypeVar("S", float, "NDArray[np.float64]")
Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


def multiply(p: Sequence[S], q: Sequence[S]) -> tuple[S, S, S, S]:
    """Hamilton product ``p (x) q``."""
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    return (
        p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
        p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
        p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
        p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
    )


def conjugate(q: Sequence[S]) -> tuple[S, S, S, S]:
    """Conjugate ``q*``, the inverse ``q^-1`` of a unit quaternion."""
    q0, q1, q2, q3 = q
    return (q0, -q1, -q2, -q3)


def error(q: Sequence[S], q_d: Sequence[S]) -> tuple[S, S, S, S]:
    """Error quaternion of eq. (7), ``qe = qd* (x) q`` in Hamilton order (see module doc)."""
    d0, d1, d2, d3 = q_d
    q0, q1, q2, q3 = q
    return (
        d0 * q0 + d1 * q1 + d2 * q2 + d3 * q3,
        d0 * q1 - d1 * q0 - d2 * q3 + d3 * q2,
        d0 * q2 + d1 * q3 - d2 * q0 - d3 * q1,
        d0 * q3 - d1 * q2 + d2 * q1 - d3 * q0,
    )


def kinematics(q: Sequence[S], omega_rad_s: Sequence[S]) -> tuple[S, S, S, S]:
    """Quaternion derivative of eq. (5), ``1/2 Xi(q) omega``, omega in body axes (rad/s)."""
    q0, q1, q2, q3 = q
    w1, w2, w3 = omega_rad_s
    return (
        -0.5 * (q1 * w1 + q2 * w2 + q3 * w3),
        0.5 * (q0 * w1 + q2 * w3 - q3 * w2),
        0.5 * (q0 * w2 + q3 * w1 - q1 * w3),
        0.5 * (q0 * w3 + q1 * w2 - q2 * w1),
    )


def dcm(q: Sequence[float]) -> NDArray[np.float64]:
    """Matrix ``C(q)`` of eq. (3) (NED to body), as a 3x3 array."""
    import numpy as np

    q0 = q[0]
    v = np.asarray(q[1:4], dtype=float)
    skew = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return (q0 * q0 - v @ v) * np.eye(3) + 2.0 * (np.outer(v, v) - q0 * skew)


def ned_to_body(q: Sequence[S], v: Sequence[S]) -> tuple[S, S, S]:
    """``C(q) v``: a NED vector in body (FRD) coordinates."""
    q0, q1, q2, q3 = q
    x, y, z = v
    # C(q) v = v - q0 t + qv x t with t = 2 qv x v (rotation by q*), expanded for speed.
    tx = 2.0 * (q2 * z - q3 * y)
    ty = 2.0 * (q3 * x - q1 * z)
    tz = 2.0 * (q1 * y - q2 * x)
    return (
        x - q0 * tx + (q2 * tz - q3 * ty),
        y - q0 * ty + (q3 * tx - q1 * tz),
        z - q0 * tz + (q1 * ty - q2 * tx),
    )


def body_to_ned(q: Sequence[S], v: Sequence[S]) -> tuple[S, S, S]:
    """``C(q)^T v``: a body (FRD) vector in NED coordinates."""
    q0, q1, q2, q3 = q
    return ned_to_body((q0, -q1, -q2, -q3), v)


def norm(q: Sequence[float]) -> float:
    """Euclidean norm of a quaternion given as floats."""
    q0, q1, q2, q3 = q
    return math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)


def normalized(q: Sequence[float]) -> Quat | None:
    """``q / |q|``, or None when ``q`` is zero, NaN or infinite (a rejected reference)."""
    if len(q) != 4 or not all(math.isfinite(c) for c in q):
        return None
    n = norm(q)
    if not math.isfinite(n) or n < 1e-6:
        return None
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def geodesic_angle_rad(q_e: Sequence[float] | NDArray[np.float64]) -> float | NDArray[np.float64]:
    """Rotation angle of a unit error quaternion, ``2 acos(|q0|)`` in [0, pi] (rad).

    Accepts one quaternion or an ``(N, 4)`` array.
    """
    import numpy as np

    q0 = np.asarray(q_e, dtype=float)[..., 0]
    angle = 2.0 * np.arccos(np.minimum(np.abs(q0), 1.0))
    return float(angle) if angle.ndim == 0 else angle


def from_euler_zyx(
    roll_rad: ArrayLike, pitch_rad: ArrayLike, yaw_rad: ArrayLike
) -> NDArray[np.float64]:
    """Quaternion from ZYX (yaw, pitch, roll) Euler angles, ``q = qz(yaw) qy(pitch) qx(roll)``.

    Scalars give shape ``(4,)``; arrays of N angles give ``(N, 4)``.
    """
    import numpy as np

    hr = 0.5 * np.asarray(roll_rad, dtype=float)
    hp = 0.5 * np.asarray(pitch_rad, dtype=float)
    hy = 0.5 * np.asarray(yaw_rad, dtype=float)
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def to_euler_zyx(q: ArrayLike) -> NDArray[np.float64]:
    """ZYX Euler angles ``[roll, pitch, yaw]`` (rad) of a quaternion or ``(N, 4)`` array.

    Pitch is in [-pi/2, pi/2]; roll and yaw in (-pi, pi].  At pitch +-pi/2 (gimbal lock)
    only roll -+ yaw is defined: yaw is given as 0 and roll as ``2 atan2(q1, q0)``, where
    the general formulas would read noise (a 30 deg roll came back as 90 deg).
    """
    import numpy as np

    a = np.asarray(q, dtype=float)
    q0, q1, q2, q3 = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    s = 2.0 * (q0 * q2 - q3 * q1)
    roll = np.arctan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    pitch = np.arcsin(np.clip(s, -1.0, 1.0))
    yaw = np.arctan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    locked = np.abs(s) > GIMBAL_LOCK
    if np.any(locked):
        roll = np.where(locked, _wrap_pi(2.0 * np.arctan2(q1, q0)), roll)
        yaw = np.where(locked, 0.0, yaw)
    return np.stack([roll, pitch, yaw], axis=-1)


GIMBAL_LOCK = 1.0 - 1e-12
"""``|sin(pitch)|`` above which roll and yaw are taken as at pitch +-pi/2."""


def _wrap_pi(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """``angle`` (rad) wrapped to (-pi, pi]."""
    import numpy as np

    return -((-np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi)


def euler_zyx(q: Sequence[float]) -> tuple[float, float, float]:
    """:func:`to_euler_zyx` for one quaternion on plain floats (the 76 Hz loop)."""
    q0, q1, q2, q3 = q
    s = 2.0 * (q0 * q2 - q3 * q1)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    if abs(s) > GIMBAL_LOCK:
        roll = 2.0 * math.atan2(q1, q0)
        roll = roll - 2.0 * math.pi if roll > math.pi else (
            roll + 2.0 * math.pi if roll <= -math.pi else roll)
        return (roll, pitch, 0.0)
    return (
        math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2)),
        pitch,
        math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3)),
    )


def from_euler_deg(euler_deg: Sequence[float]) -> Quat:
    """Unit quaternion (body FRD to NED) of ZYX Euler angles in degrees (roll, pitch, yaw).

    :func:`from_euler_zyx` for one attitude, on plain floats.
    """
    q = from_euler_zyx(*(math.radians(a) for a in euler_deg))
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def level_with_heading(q: Sequence[float]) -> Quat:
    """The level attitude with the ZYX yaw of ``q`` (unit, scalar first, body FRD to NED).

    ``yaw = atan2(2 (q0 q3 + q1 q2), 1 - 2 (q2^2 + q3^2))`` (as :func:`to_euler_zyx`); the
    result is ``[cos(yaw/2), 0, 0, sin(yaw/2)]``, scalar part >= 0.  At pitch +-90 deg the
    yaw is not defined and this returns whatever the formula gives.
    """
    q0, q1, q2, q3 = q
    yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def multiply_batch(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Hamilton product of ``(N, 4)`` (or broadcastable) arrays."""
    import numpy as np

    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    return np.stack(multiply(np.moveaxis(p, -1, 0), np.moveaxis(q, -1, 0)), axis=-1)


def error_batch(q: NDArray[np.float64], q_d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Error quaternions (7) of ``(N, 4)`` attitudes against ``(4,)`` or ``(N, 4)`` references."""
    import numpy as np

    q = np.asarray(q, dtype=float)
    q_d = np.broadcast_to(np.asarray(q_d, dtype=float), q.shape)
    return np.stack(error(np.moveaxis(q, -1, 0), np.moveaxis(q_d, -1, 0)), axis=-1)
