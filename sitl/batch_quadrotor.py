"""Many quadrotors at once: the batch law, the mixer and eqs. (32)-(42) on numpy arrays.

The numpy reference of the quadrotor Monte Carlo loop (region of attraction, Remark 4):
each control period the law (44) on the true state, the allocation of
:meth:`airframe.mixer.QuadrotorGeometry.allocate` (rotor speed limits ``0 <= s_i <=
s_max``, roll and pitch first, then thrust, yaw last) with the collective thrust ``T = m g``
(section 5: ``T >= mg``), the normalised motor commands, and the model of
:class:`sitl.quadrotor.Quadrotor` (motor lag, gyroscopic torque (38), thrust (33))
integrated by the same RK4 as :class:`sitl.plant.Plant`.  No ground: the height lost is a
per-case figure instead.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from airframe.mixer import QuadrotorGeometry
from sitl.batch import LoopSpec, _Tracker
from sitl.integrator import renormalise_quaternion, rk4_step
from sitl.quadrotor import Quadrotor

Array = NDArray[np.float64]


def allocate_batch(
    geo: QuadrotorGeometry, g1: Array, g2: Array, g3: Array, thrust_n: float
) -> tuple[Array, Array, Array, Array, NDArray[np.bool_]]:
    """:meth:`QuadrotorGeometry.allocate` on arrays: ``(s1^2, s2^2, s3^2, s4^2, limited)``.

    The same policy and arithmetic, one branch of the scalar form per ``np.where``.
    """
    b = geo.thrust_coeff_n_s2
    db = geo.arm_length_m * b
    k4 = 4.0 * geo.drag_coeff_nm_s2
    top = geo.max_speed_rad_s**2
    finite = np.isfinite(g1) & np.isfinite(g2) & np.isfinite(g3) & np.isfinite(thrust_n)
    g1, g2, g3 = (np.where(finite, g, 0.0) for g in (g1, g2, g3))
    a1 = g1 / (2.0 * db)
    a2 = g2 / (2.0 * db)
    half = 0.5 * top
    over1, over2 = np.abs(a1) > half, np.abs(a2) > half
    limited = over1 | over2
    a1 = np.where(over1, np.copysign(half, a1), a1)
    a2 = np.where(over2, np.copysign(half, a2), a2)
    c_want = max(thrust_n, 0.0) / (4.0 * b) if np.isfinite(thrust_n) else 0.0
    y_want = g3 / k4
    p, r = np.abs(a2), np.abs(a1)
    lo = np.maximum(p - c_want, c_want + r - top)
    hi = np.minimum(top - c_want - p, c_want - r)
    eps = np.maximum(1e-12 * np.maximum(np.maximum(c_want, p), np.maximum(r, np.abs(y_want))),
                     1e-300)
    fits = (lo - eps <= y_want) & (y_want <= hi + eps)
    seg0, seg1 = np.minimum(0.0, y_want), np.maximum(0.0, y_want)
    kink_lo, kink_hi = 0.5 * (p - r), 0.5 * (r - p)

    def low(y: Array) -> Array:
        return np.maximum(p - y, r + y)

    def up(y: Array) -> Array:
        return top - np.maximum(p + y, r - y)

    c_lo = np.minimum(low(seg0), low(seg1))
    c_lo = np.where((seg0 < kink_lo) & (kink_lo < seg1), np.minimum(c_lo, low(kink_lo)), c_lo)
    c_hi = np.maximum(up(seg0), up(seg1))
    c_hi = np.where((seg0 < kink_hi) & (kink_hi < seg1), np.maximum(c_hi, up(kink_hi)), c_hi)
    c_fix = np.minimum(np.maximum(c_want, c_lo), c_hi)
    lo2 = np.maximum(p - c_fix, c_fix + r - top)
    hi2 = np.minimum(top - c_fix - p, c_fix - r)
    y_fix = np.minimum(np.maximum(y_want, lo2), hi2)
    c = np.where(fits, c_want, c_fix)
    y = np.where(fits, y_want, y_fix)
    limited = limited | ~fits | ~finite
    sr = [np.minimum(np.maximum(base + sgn * y, 0.0), top)
          for base, sgn in ((c + a2, 1.0), (c + a1, -1.0), (c - a2, 1.0), (c - a1, -1.0))]
    sr = [np.where(finite, s, 0.0) for s in sr]
    return sr[0], sr[1], sr[2], sr[3], limited


def speed_commands(geo: QuadrotorGeometry, speeds_sq: Array) -> Array:
    """Rotor speed commands (rad/s) as the autopilot sends them: ``s_max clip(sqrt(sr)/s_max)``.

    :meth:`~QuadrotorGeometry.commands_from_speeds_sq` then
    :meth:`~QuadrotorGeometry.speeds_from_commands`, on arrays.
    """
    smax = geo.max_speed_rad_s
    u = np.sqrt(speeds_sq) * (1.0 / smax)
    inside = (u >= 0.0) & (u <= 1.0)
    return smax * np.where(inside, u, np.where(~(u > 0.0), 0.0, 1.0))


def quadrotor_metrics(spec: LoopSpec, q0: Array, omega0_rad_s: Array) -> Array:
    """Numpy reference: N quadrotors from ``q0`` ``(N, 4)`` and rates ``(N, 3)``.

    Rotors start at hover speed; the law (44) with ``T = m g``; per-case figures of
    :data:`sitl.batch.COLUMNS`.
    """
    vehicle = spec.vehicle
    geo = vehicle.geometry
    quad = Quadrotor(vehicle)
    law = spec.law()
    q0 = np.asarray(q0, dtype=float)
    w0 = np.asarray(omega0_rad_s, dtype=float)
    n = q0.shape[0]
    hover = geo.hover_speed_rad_s(vehicle.hover_thrust_n)
    y = ([np.zeros(n) for _ in range(6)] + [c.copy() for c in q0.T] + [c.copy() for c in w0.T]
         + [np.full(n, hover) for _ in range(4)])
    h = spec.period_s / spec.substeps
    track = _Tracker(spec, n)
    top = np.zeros(n)  # the largest z (drop) so far
    loss = np.zeros(n)  # ... at the last sample outside the settling band or the one after
    limited = np.zeros(n, dtype=np.int64)
    zero3 = (0.0, 0.0, 0.0)
    for k in range(spec.steps + 1):
        out = law.torque_batch(np.stack(y[6:10], axis=1), np.stack(y[10:13], axis=1))
        was_out = track.last5 == k - 1
        track.sample(k, y[6], y[10:13], out.gamma_nm)
        np.maximum(top, y[2], out=top)
        loss = np.where(was_out | (track.last5 == k), top, loss)
        if k == spec.steps:
            break
        g = out.gamma_nm
        *sr, lim = allocate_batch(geo, g[:, 0], g[:, 1], g[:, 2], vehicle.hover_thrust_n)
        limited += lim
        command = [speed_commands(geo, s) for s in sr]
        for _ in range(spec.substeps):
            y = renormalise_quaternion(
                rk4_step(quad.derivative, y, h, command, zero3, zero3), Quadrotor.Q_START)
    return track.result(height_loss_m=loss, limited=limited)
