"""Many rigid bodies at once: the batch law closed around eqs. (5)-(6) on numpy arrays.

For Monte Carlo checks of almost-global stability (Theorem 1): N initial attitudes and
rates, the law sampled at the control rate (zero-order hold, as on the vehicle) and the
dynamics integrated with the same RK4 as the single-vehicle simulator, every component an
array of N values.  No sensor model: the law sees the true state.

:func:`rigid_body_metrics` is the numpy reference of the Monte Carlo closed loop: the same
loop with the per-case figures of :data:`COLUMNS` tracked sample by sample (the compiled
kernels of :mod:`sitl.kernels` compute the same arithmetic case by case).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from airframe.vehicle import Vehicle
from autopilot import quaternion as quat
from autopilot.law import AttitudeLaw, BoundedLaw, Gains, UnboundedLaw, lyapunov_w
from sitl.integrator import renormalise_quaternion, rk4_step
from sitl.montecarlo_options import LAWS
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


def uniform_quaternions(count: int, rng: np.random.Generator) -> Array:
    """``count`` unit quaternions uniform on SO(3) (Shoemake's subgroup algorithm), ``(N, 4)``.

    With ``u1, u2, u3`` uniform in [0, 1): ``q = (sqrt(1-u1) sin 2 pi u2, sqrt(1-u1) cos 2 pi
    u2, sqrt(u1) sin 2 pi u3, sqrt(u1) cos 2 pi u3)`` (K. Shoemake, Graphics Gems III, 1992).
    """
    u = rng.random((count, 3))
    a, b = np.sqrt(1.0 - u[:, 0]), np.sqrt(u[:, 0])
    t2, t3 = 2.0 * np.pi * u[:, 1], 2.0 * np.pi * u[:, 2]
    return np.stack([a * np.sin(t2), a * np.cos(t2), b * np.sin(t3), b * np.cos(t3)], axis=1)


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


# --- the Monte Carlo closed loop with per-case figures -------------------------------------

SETTLE_BAND_DEG = 5.0
"""Settling band of the geodesic error (deg), as ``settle_time_s`` of ``sitl simulate``."""
CONVERGED_BAND_DEG = 1.0
"""A case has converged when its geodesic error is below this band (deg) ..."""
CONVERGED_WINDOW_S = 1.0
"""... at every sample of the last second of the run."""
BOUND_TOL_NM = 1e-9
"""A commanded |Gamma_i| above gamma_max_i + this is a torque-bound violation."""

COLUMNS = ("settle_time_s", "converged", "final_error_deg", "torque_bound_violations",
           "rate_over_rho_1", "rate_over_rho_2", "rate_over_rho_3", "travelled_rad",
           "height_loss_m", "limited_samples")
"""Per-case figures, the columns of the ``(N, len(COLUMNS))`` matrix every loop returns.

``settle_time_s``: the sample time after which the geodesic error stays within
:data:`SETTLE_BAND_DEG` (0 if always, ``inf`` if never); ``converged`` 1.0 or 0.0;
``rate_over_rho_i``: the largest ``|omega_i| / rho_i`` (Corollary 1); ``travelled_rad``:
the rotation travelled, ``integral |omega| dt`` (trapezoids over the samples);
``height_loss_m``: the largest drop below the initial height until the attitude has
settled, i.e. over the samples up to the one ``settle_time_s`` names (quadrotor, thrust
``T = m g``: once level the vehicle keeps the vertical speed it gained, which an altitude
loop would cancel; 0 on the rigid body); ``limited_samples``: control steps whose rotor
allocation had to be limited.
"""
SETTLE, CONVERGED, FINAL_ERROR, VIOLATIONS, RATE1, RATE2, RATE3, TRAVEL, HEIGHT_LOSS, \
    LIMITED = range(len(COLUMNS))


@dataclass(frozen=True, slots=True)
class LoopSpec:
    """Everything a batch closed loop needs, as plain numbers (picklable, kernel-friendly).

    ``saturate`` False is the unbounded law (31); ``sign_selection`` False is eq. (11).
    ``steps`` control periods of ``period_s`` (law at each sample, zero-order hold),
    ``substeps`` RK4 steps per period, as :class:`sitl.plant.Plant`.
    """

    gains: Gains
    saturate: bool
    sign_selection: bool
    vehicle: Vehicle
    steps: int

    @classmethod
    def of(cls, law_name: str, gains: Gains, vehicle: Vehicle, duration_s: float) -> LoopSpec:
        """Spec of a law by name over ``duration_s`` of simulated time.

        ``bounded`` (26), ``no-sign-selection`` (11), ``unbounded`` (31).
        """
        if law_name not in LAWS:
            raise ValueError(f"unknown law {law_name!r}; choose one of {', '.join(LAWS)}")
        saturate, sign = LAWS[law_name]
        steps = max(1, round(duration_s / vehicle.control_period_s))
        return cls(gains, saturate, sign, vehicle, steps)

    @property
    def period_s(self) -> float:
        """Control period T (s)."""
        return self.vehicle.control_period_s

    @property
    def substeps(self) -> int:
        """RK4 steps per control period."""
        return self.vehicle.physics_substeps

    @property
    def window_samples(self) -> int:
        """Samples in the last :data:`CONVERGED_WINDOW_S` of the run."""
        return round(CONVERGED_WINDOW_S / self.period_s)

    def law(self) -> AttitudeLaw:
        """The law object of this spec (its batch form is the reference arithmetic)."""
        cls = BoundedLaw if self.saturate else UnboundedLaw
        return cls(self.gains, sign_selection=self.sign_selection)




def band_cosines() -> tuple[float, float]:
    """``cos`` of half the settling and convergence bands: outside iff ``|q0|`` is below."""
    return (math.cos(math.radians(SETTLE_BAND_DEG) / 2.0),
            math.cos(math.radians(CONVERGED_BAND_DEG) / 2.0))


class _Tracker:
    """The per-case figures of :data:`COLUMNS`, updated sample by sample (numpy reference)."""

    def __init__(self, spec: LoopSpec, n: int) -> None:
        self.spec = spec
        self.c5, self.c1 = band_cosines()
        self.rho = spec.gains.rho_rad_s
        self.gmax = np.array(spec.gains.gamma_max_nm) + BOUND_TOL_NM
        self.last5 = np.full(n, -1, dtype=np.int64)
        self.last1 = np.full(n, -1, dtype=np.int64)
        self.rate = np.zeros((n, 3))
        self.travel = np.zeros(n)
        self.prev_speed = np.zeros(n)
        self.violations = np.zeros(n, dtype=np.int64)
        self.q0 = np.ones(n)

    def sample(self, k: int, q0: Array, w: list[Array], gamma_nm: Array) -> None:
        """Record sample ``k``: scalar part of the error, rates, commanded torque."""
        a = np.abs(q0)
        self.last5 = np.where(~(a >= self.c5), k, self.last5)
        self.last1 = np.where(~(a > self.c1), k, self.last1)
        for i in range(3):
            np.maximum(self.rate[:, i], np.abs(w[i]) / self.rho[i], out=self.rate[:, i])
        speed = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        if k > 0:
            self.travel += 0.5 * (self.prev_speed + speed) * self.spec.period_s
        self.prev_speed = speed
        self.violations += np.count_nonzero(np.abs(gamma_nm) > self.gmax, axis=1)
        self.q0 = q0

    def result(self, height_loss_m: Array | None = None,
               limited: Array | None = None) -> Array:
        """The ``(N, len(COLUMNS))`` matrix."""
        spec = self.spec
        n = self.last5.shape[0]
        out = np.zeros((n, len(COLUMNS)))
        nxt = self.last5 + 1
        out[:, SETTLE] = np.where(self.last5 < 0, 0.0,
                                  np.where(nxt > spec.steps, np.inf, nxt * spec.period_s))
        out[:, CONVERGED] = self.last1 < max(0, spec.steps - spec.window_samples)
        out[:, FINAL_ERROR] = np.degrees(2.0 * np.arccos(np.minimum(np.abs(self.q0), 1.0)))
        out[:, VIOLATIONS] = self.violations
        out[:, RATE1:RATE3 + 1] = self.rate
        out[:, TRAVEL] = self.travel
        if height_loss_m is not None:
            out[:, HEIGHT_LOSS] = height_loss_m
        if limited is not None:
            out[:, LIMITED] = limited
        return out


def rigid_body_metrics(spec: LoopSpec, q0: Array, omega0_rad_s: Array) -> Array:
    """Numpy reference: N rigid bodies (5)-(6) under the spec's law, per-case figures.

    The law at each sample ``t_k = k T`` (k = 0..steps, the last one recorded only, as
    ``sitl simulate`` does), its torque held over ``[t_k, t_k + T)``.
    """
    law = spec.law()
    body = RigidBody(spec.vehicle.inertia_kg_m2)
    q0 = np.asarray(q0, dtype=float)
    w0 = np.asarray(omega0_rad_s, dtype=float)
    y = [c.copy() for c in q0.T] + [c.copy() for c in w0.T]
    h = spec.period_s / spec.substeps
    track = _Tracker(spec, q0.shape[0])
    for k in range(spec.steps + 1):
        out = law.torque_batch(np.stack(y[0:4], axis=1), np.stack(y[4:7], axis=1))
        track.sample(k, y[0], y[4:7], out.gamma_nm)
        if k == spec.steps:
            break
        torque = (out.gamma_nm[:, 0], out.gamma_nm[:, 1], out.gamma_nm[:, 2])
        for _ in range(spec.substeps):
            y = renormalise_quaternion(rk4_step(body.derivative, y, h, torque), 0)
    return track.result()
