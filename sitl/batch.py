"""Many rigid bodies at once: the batch law closed around eqs. (5)-(6) on numpy arrays.

For Monte Carlo checks of almost-global stability (Theorem 1): N initial attitudes and
rates, the law sampled at the control rate (zero-order hold, as on the vehicle) and the
dynamics integrated with the same RK4 as the single-vehicle simulator, every component an
array of N values.  No sensor model: the law sees the true state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot import quaternion as quat
from autopilot.law import AttitudeLaw, lyapunov_w
from sitl.integrator import renormalise_quaternion, rk4_step
from sitl.rigid_body import Mat3, RigidBody

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class BatchResult:
    """Final states and convergence figures of a batch run.

    ``final_error_deg`` is the geodesic error at the end, ``max_torque_nm`` the largest
    |Gamma_i| commanded per vehicle and axis, ``w_start``/``w_end`` the Lyapunov value (27).
    """

    q: Array
    omega_rad_s: Array
    final_error_deg: Array
    max_torque_nm: Array
    w_start: Array
    w_end: Array
    steps: int


def random_attitudes(count: int, rng: np.random.Generator) -> Array:
    """``count`` attitudes uniform on SO(3) (normalised 4-D Gaussians), ``(count, 4)``."""
    q = rng.standard_normal((count, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def simulate_rigid_body_batch(
    law: AttitudeLaw,
    inertia_kg_m2: Mat3 | Array,
    q0: Array,
    omega0_rad_s: Array,
    *,
    duration_s: float,
    period_s: float = 1.0 / 76.0,
    substeps: int = 2,
) -> BatchResult:
    """Fly N rigid bodies from ``q0`` ``(N, 4)`` and ``omega0`` ``(N, 3)`` to ``duration_s``."""
    body = RigidBody(inertia_kg_m2)
    q0 = np.asarray(q0, dtype=float)
    w0 = np.asarray(omega0_rad_s, dtype=float)
    y = [c.copy() for c in q0.T] + [c.copy() for c in w0.T]
    steps = max(1, round(duration_s / period_s))
    h = period_s / substeps
    max_torque = np.zeros((q0.shape[0], 3))
    for _ in range(steps):
        out = law.torque_batch(np.stack(y[0:4], axis=1), np.stack(y[4:7], axis=1))
        np.maximum(max_torque, np.abs(out.gamma_nm), out=max_torque)
        torque = (out.gamma_nm[:, 0], out.gamma_nm[:, 1], out.gamma_nm[:, 2])
        for _ in range(substeps):
            y = renormalise_quaternion(rk4_step(body.derivative, y, h, torque), 0)
    q = np.stack(y[0:4], axis=1)
    w = np.stack(y[4:7], axis=1)
    kappa = law.gains.kappa
    j = body.inertia_kg_m2
    return BatchResult(
        q=q,
        omega_rad_s=w,
        final_error_deg=np.degrees(quat.geodesic_angle_rad(q)),
        max_torque_nm=max_torque,
        w_start=np.asarray(lyapunov_w(q0, w0, j, kappa)),
        w_end=np.asarray(lyapunov_w(q, w, j, kappa)),
        steps=steps,
    )
