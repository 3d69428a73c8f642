"""Compiled batch kernels (numba): the Monte Carlo closed loops case by case.

The same arithmetic as the numpy references :func:`sitl.batch.rigid_body_metrics` and
:func:`sitl.batch_quadrotor.quadrotor_metrics` (the law of :mod:`autopilot.law`, the
allocation of :meth:`airframe.mixer.QuadrotorGeometry.allocate`, the models of
:mod:`sitl.rigid_body` and :mod:`sitl.quadrotor`, the RK4 of :mod:`sitl.integrator`), in
the same order, written on scalars: each case runs its whole trajectory in registers and
leaves one row of :data:`sitl.batch.COLUMNS`.  Compiled on first use and cached on disk
(``cache=True``); ``nogil`` so that threads of a Dask worker run them in parallel.

Without numba (:data:`AVAILABLE` False) :func:`run_metrics` uses the numpy references.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sitl.batch import (
    BOUND_TOL_NM,
    COLUMNS,
    LoopSpec,
    band_cosines,
    rigid_body_metrics,
)
from sitl.batch_quadrotor import quadrotor_metrics

Array = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Mat = tuple[float, ...]

try:
    import numba
except ImportError:  # the numpy references stay the fallback
    numba = None

AVAILABLE = numba is not None
BACKENDS = ("numba", "numpy") if AVAILABLE else ("numpy",)


def _jit(fn: Any) -> Any:
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn) if AVAILABLE else fn


@_jit
def _law(q0: float, q1: float, q2: float, q3: float, w1: float, w2: float, w3: float,
         kappa: float, kor: Vec3, gmax: Vec3, saturate: bool,
         sign: bool) -> tuple[float, float, float]:
    """Eq. (26)/(11)/(31): :meth:`autopilot.law._QuaternionPD.torque` for ``q_d = 1``."""
    if not (math.isfinite(q0) and math.isfinite(q1) and math.isfinite(q2)
            and math.isfinite(q3) and math.isfinite(w1) and math.isfinite(w2)
            and math.isfinite(w3)):
        return 0.0, 0.0, 0.0
    k = kappa
    if sign and q0 < 0.0:
        k = -k
    u1 = -(kor[0] * w1 + k * q1)
    u2 = -(kor[1] * w2 + k * q2)
    u3 = -(kor[2] * w3 + k * q3)
    if not saturate:
        return u1, u2, u3
    g1, g2, g3 = gmax
    return (g1 if u1 > g1 else (-g1 if u1 < -g1 else u1),
            g2 if u2 > g2 else (-g2 if u2 < -g2 else u2),
            g3 if u3 > g3 else (-g3 if u3 < -g3 else u3))


@_jit
def _attitude(q0: float, q1: float, q2: float, q3: float, w1: float, w2: float, w3: float,
              t1: float, t2: float, t3: float, j: Mat, ji: Mat,
              diagonal: bool) -> tuple[float, float, float, float, float, float, float]:
    """Eqs. (5)-(6): :meth:`sitl.rigid_body.RigidBody.attitude_derivative`."""
    if diagonal:
        h1, h2, h3 = j[0] * w1, j[4] * w2, j[8] * w3
        r1 = t1 - (w2 * h3 - w3 * h2)
        r2 = t2 - (w3 * h1 - w1 * h3)
        r3 = t3 - (w1 * h2 - w2 * h1)
        a1, a2, a3 = ji[0] * r1, ji[4] * r2, ji[8] * r3
    else:
        h1 = j[0] * w1 + j[1] * w2 + j[2] * w3
        h2 = j[3] * w1 + j[4] * w2 + j[5] * w3
        h3 = j[6] * w1 + j[7] * w2 + j[8] * w3
        r1 = t1 - (w2 * h3 - w3 * h2)
        r2 = t2 - (w3 * h1 - w1 * h3)
        r3 = t3 - (w1 * h2 - w2 * h1)
        a1 = ji[0] * r1 + ji[1] * r2 + ji[2] * r3
        a2 = ji[3] * r1 + ji[4] * r2 + ji[5] * r3
        a3 = ji[6] * r1 + ji[7] * r2 + ji[8] * r3
    return (-0.5 * (q1 * w1 + q2 * w2 + q3 * w3), 0.5 * (q0 * w1 + q2 * w3 - q3 * w2),
            0.5 * (q0 * w2 + q3 * w1 - q1 * w3), 0.5 * (q0 * w3 + q1 * w2 - q2 * w1),
            a1, a2, a3)


@_jit
def _rigid_rhs(y: Any, t1: float, t2: float, t3: float, j: Mat, ji: Mat,
               diagonal: bool) -> Any:
    return _attitude(y[0], y[1], y[2], y[3], y[4], y[5], y[6], t1, t2, t3, j, ji, diagonal)


@_jit
def _axpy7(y: Any, a: float, d: Any) -> Any:
    return (y[0] + a * d[0], y[1] + a * d[1], y[2] + a * d[2], y[3] + a * d[3],
            y[4] + a * d[4], y[5] + a * d[5], y[6] + a * d[6])


@_jit
def _rk4_7(y: Any, d1: Any, d2: Any, d3: Any, d4: Any, h6: float) -> Any:
    a0 = y[0] + h6 * (d1[0] + 2.0 * (d2[0] + d3[0]) + d4[0])
    a1 = y[1] + h6 * (d1[1] + 2.0 * (d2[1] + d3[1]) + d4[1])
    a2 = y[2] + h6 * (d1[2] + 2.0 * (d2[2] + d3[2]) + d4[2])
    a3 = y[3] + h6 * (d1[3] + 2.0 * (d2[3] + d3[3]) + d4[3])
    inv = (a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3) ** -0.5
    return (a0 * inv, a1 * inv, a2 * inv, a3 * inv,
            y[4] + h6 * (d1[4] + 2.0 * (d2[4] + d3[4]) + d4[4]),
            y[5] + h6 * (d1[5] + 2.0 * (d2[5] + d3[5]) + d4[5]),
            y[6] + h6 * (d1[6] + 2.0 * (d2[6] + d3[6]) + d4[6]))


@_jit
def _rigid_hold(y: Any, t1: float, t2: float, t3: float, h: float, substeps: int, j: Mat,
                ji: Mat, diagonal: bool) -> Any:
    """``substeps`` RK4 steps (:func:`sitl.integrator.rk4_step`, renormalised) of (5)-(6)."""
    hh = 0.5 * h
    h6 = h / 6.0
    for _ in range(substeps):
        d1 = _rigid_rhs(y, t1, t2, t3, j, ji, diagonal)
        d2 = _rigid_rhs(_axpy7(y, hh, d1), t1, t2, t3, j, ji, diagonal)
        d3 = _rigid_rhs(_axpy7(y, hh, d2), t1, t2, t3, j, ji, diagonal)
        d4 = _rigid_rhs(_axpy7(y, h, d3), t1, t2, t3, j, ji, diagonal)
        y = _rk4_7(y, d1, d2, d3, d4, h6)
    return y


@_jit
def _quad_rhs(y: Array, cmd: Any, c: Any, j: Mat, ji: Mat, diagonal: bool,
              out: Array) -> None:
    """:meth:`sitl.quadrotor.Quadrotor.derivative` with no external torque or force."""
    db, k, jr, b, inv_m, g, inv_tau = c
    q0, q1, q2, q3 = y[6], y[7], y[8], y[9]
    w1, w2, w3 = y[10], y[11], y[12]
    s1, s2, s3, s4 = y[13], y[14], y[15], y[16]
    r1, r2, r3, r4 = s1 * s1, s2 * s2, s3 * s3, s4 * s4
    spin = jr * (s1 - s2 + s3 - s4)
    t1 = db * (r2 - r4) + 0.0 + spin * w2
    t2 = db * (r1 - r3) + 0.0 - spin * w1
    t3 = k * (r1 - r2 + r3 - r4) + 0.0
    tm = b * (r1 + r2 + r3 + r4) * inv_m
    a = _attitude(q0, q1, q2, q3, w1, w2, w3, t1, t2, t3, j, ji, diagonal)
    out[0], out[1], out[2] = y[3], y[4], y[5]
    out[3] = -tm * 2.0 * (q1 * q3 + q0 * q2) + 0.0 * inv_m
    out[4] = -tm * 2.0 * (q2 * q3 - q0 * q1) + 0.0 * inv_m
    out[5] = g - tm * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) + 0.0 * inv_m
    out[6], out[7], out[8], out[9] = a[0], a[1], a[2], a[3]
    out[10], out[11], out[12] = a[4], a[5], a[6]
    out[13] = (cmd[0] - s1) * inv_tau
    out[14] = (cmd[1] - s2) * inv_tau
    out[15] = (cmd[2] - s3) * inv_tau
    out[16] = (cmd[3] - s4) * inv_tau


@_jit
def _quad_hold(y: Array, cmd: Any, c: Any, h: float, substeps: int, j: Mat, ji: Mat,
               diagonal: bool, yt: Array, d1: Array, d2: Array, d3: Array,
               d4: Array) -> None:
    """``substeps`` RK4 steps of the quadrotor model on ``y`` (17,), in place."""
    hh = 0.5 * h
    h6 = h / 6.0
    for _ in range(substeps):
        _quad_rhs(y, cmd, c, j, ji, diagonal, d1)
        for i in range(17):
            yt[i] = y[i] + hh * d1[i]
        _quad_rhs(yt, cmd, c, j, ji, diagonal, d2)
        for i in range(17):
            yt[i] = y[i] + hh * d2[i]
        _quad_rhs(yt, cmd, c, j, ji, diagonal, d3)
        for i in range(17):
            yt[i] = y[i] + h * d3[i]
        _quad_rhs(yt, cmd, c, j, ji, diagonal, d4)
        for i in range(17):
            y[i] = y[i] + h6 * (d1[i] + 2.0 * (d2[i] + d3[i]) + d4[i])
        inv = (y[6] * y[6] + y[7] * y[7] + y[8] * y[8] + y[9] * y[9]) ** -0.5
        y[6], y[7], y[8], y[9] = y[6] * inv, y[7] * inv, y[8] * inv, y[9] * inv


@_jit
def _allocate(g1: float, g2: float, g3: float, thrust: float,
              geo: Any) -> tuple[float, float, float, float, bool]:
    """:meth:`airframe.mixer.QuadrotorGeometry.allocate`: ``(s1^2 .. s4^2, limited)``."""
    b, db, k4, top, _ = geo
    if not (math.isfinite(g1) and math.isfinite(g2) and math.isfinite(g3)
            and math.isfinite(thrust)):
        return 0.0, 0.0, 0.0, 0.0, True
    a1 = g1 / (2.0 * db)
    a2 = g2 / (2.0 * db)
    half = 0.5 * top
    limited = False
    if abs(a1) > half:
        a1, limited = math.copysign(half, a1), True
    if abs(a2) > half:
        a2, limited = math.copysign(half, a2), True
    c_want = max(thrust, 0.0) / (4.0 * b)
    y_want = g3 / k4
    p, r = abs(a2), abs(a1)
    lo, hi = max(p - c_want, c_want + r - top), min(top - c_want - p, c_want - r)
    eps = max(1e-12 * max(max(c_want, p), max(r, abs(y_want))), 1e-300)
    if lo - eps <= y_want <= hi + eps:
        c, y = c_want, y_want
    else:
        limited = True
        s0, s1 = min(0.0, y_want), max(0.0, y_want)
        kl, kh = 0.5 * (p - r), 0.5 * (r - p)
        c_lo = min(max(p - s0, r + s0), max(p - s1, r + s1))
        if s0 < kl < s1:
            c_lo = min(c_lo, max(p - kl, r + kl))
        c_hi = max(top - max(p + s0, r - s0), top - max(p + s1, r - s1))
        if s0 < kh < s1:
            c_hi = max(c_hi, top - max(p + kh, r - kh))
        c = min(max(c_want, c_lo), c_hi)
        lo, hi = max(p - c, c + r - top), min(top - c - p, c - r)
        y = min(max(y_want, lo), hi)
    return (min(max(c + a2 + y, 0.0), top), min(max(c + a1 - y, 0.0), top),
            min(max(c - a2 + y, 0.0), top), min(max(c - a1 - y, 0.0), top), limited)


@_jit
def _speed(sr: float, smax: float) -> float:
    """Commanded speed of ``s^2`` through the normalised command, as the autopilot sends it."""
    v = math.sqrt(sr) * (1.0 / smax)
    return smax * (v if 0.0 <= v <= 1.0 else (0.0 if not v > 0.0 else 1.0))


@_jit
def _motor_commands(g1: float, g2: float, g3: float, thrust: float,
                    geo: Any) -> tuple[tuple[float, float, float, float], bool]:
    s1, s2, s3, s4, limited = _allocate(g1, g2, g3, thrust, geo)
    smax = geo[4]
    return (_speed(s1, smax), _speed(s2, smax), _speed(s3, smax), _speed(s4, smax)), limited


@_jit
def _finish(out: Array, i: int, last5: int, last1: int, steps: int, window: int,
            period: float, q0: float, rates: Any, travel: float, viol: int, loss: float,
            lim: int) -> None:
    """Row ``i`` of :data:`sitl.batch.COLUMNS` from the tracked values."""
    nxt = last5 + 1
    out[i, 0] = 0.0 if last5 < 0 else (math.inf if nxt > steps else nxt * period)
    out[i, 1] = 1.0 if last1 < max(0, steps - window) else 0.0
    out[i, 2] = math.degrees(2.0 * math.acos(min(abs(q0), 1.0)))
    out[i, 3] = viol
    out[i, 4], out[i, 5], out[i, 6] = rates
    out[i, 7] = travel
    out[i, 8] = loss
    out[i, 9] = lim


@_jit
def _violations(g1: float, g2: float, g3: float, gmax: Vec3, tol: float) -> int:
    return (int(abs(g1) > gmax[0] + tol) + int(abs(g2) > gmax[1] + tol)
            + int(abs(g3) > gmax[2] + tol))


@_jit
def _rigid_loop(q0s: Array, w0s: Array, kappa: float, kor: Vec3, gmax: Vec3, rho: Vec3,
                saturate: bool, sign: bool, j: Mat, ji: Mat, diagonal: bool, period: float,
                substeps: int, steps: int, window: int, c5: float, c1: float, tol: float,
                out: Array) -> None:
    """Each rigid body's whole trajectory; one row of :data:`sitl.batch.COLUMNS` each."""
    h = period / substeps
    for i in range(q0s.shape[0]):
        y = (q0s[i, 0], q0s[i, 1], q0s[i, 2], q0s[i, 3], w0s[i, 0], w0s[i, 1], w0s[i, 2])
        last5 = last1 = -1
        r1 = r2 = r3 = travel = prev = 0.0
        viol = 0
        for k in range(steps + 1):
            g1, g2, g3 = _law(y[0], y[1], y[2], y[3], y[4], y[5], y[6], kappa, kor, gmax,
                              saturate, sign)
            aq = abs(y[0])
            if not aq >= c5:
                last5 = k
            if not aq > c1:
                last1 = k
            r1 = max(r1, abs(y[4]) / rho[0])
            r2 = max(r2, abs(y[5]) / rho[1])
            r3 = max(r3, abs(y[6]) / rho[2])
            speed = math.sqrt(y[4] * y[4] + y[5] * y[5] + y[6] * y[6])
            if k > 0:
                travel += 0.5 * (prev + speed) * period
            prev = speed
            viol += _violations(g1, g2, g3, gmax, tol)
            if k == steps:
                break
            y = _rigid_hold(y, g1, g2, g3, h, substeps, j, ji, diagonal)
        _finish(out, i, last5, last1, steps, window, period, y[0], (r1, r2, r3), travel,
                viol, 0.0, 0)


@_jit
def _quad_loop(q0s: Array, w0s: Array, hover: float, kappa: float, kor: Vec3, gmax: Vec3,
               rho: Vec3, saturate: bool, sign: bool, j: Mat, ji: Mat, diagonal: bool,
               c: Any, geo: Any, thrust: float, period: float, substeps: int, steps: int,
               window: int, c5: float, c1: float, tol: float, out: Array) -> None:
    """Each quadrotor's whole trajectory; one row of :data:`sitl.batch.COLUMNS` each."""
    h = period / substeps
    y = np.empty(17)
    yt, d1, d2, d3, d4 = (np.empty(17), np.empty(17), np.empty(17), np.empty(17),
                          np.empty(17))
    for i in range(q0s.shape[0]):
        y[:6] = 0.0
        for m in range(4):
            y[6 + m] = q0s[i, m]
            y[13 + m] = hover
        for m in range(3):
            y[10 + m] = w0s[i, m]
        last5 = last1 = -1
        r1 = r2 = r3 = travel = prev = loss = top = 0.0
        viol = lim = 0
        for k in range(steps + 1):
            g1, g2, g3 = _law(y[6], y[7], y[8], y[9], y[10], y[11], y[12], kappa, kor, gmax,
                              saturate, sign)
            aq = abs(y[6])
            was_out = last5 == k - 1
            if not aq >= c5:
                last5 = k
            if not aq > c1:
                last1 = k
            top = max(top, y[2])
            if was_out or last5 == k:  # height lost until the settle sample
                loss = top
            r1 = max(r1, abs(y[10]) / rho[0])
            r2 = max(r2, abs(y[11]) / rho[1])
            r3 = max(r3, abs(y[12]) / rho[2])
            speed = math.sqrt(y[10] * y[10] + y[11] * y[11] + y[12] * y[12])
            if k > 0:
                travel += 0.5 * (prev + speed) * period
            prev = speed
            viol += _violations(g1, g2, g3, gmax, tol)
            if k == steps:
                break
            cmd, limited = _motor_commands(g1, g2, g3, thrust, geo)
            lim += int(limited)
            _quad_hold(y, cmd, c, h, substeps, j, ji, diagonal, yt, d1, d2, d3, d4)
        _finish(out, i, last5, last1, steps, window, period, y[6], (r1, r2, r3), travel,
                viol, loss, lim)


@_jit
def _advance(quad: bool, states: Array, hover: float, kappa: float, kor: Vec3, gmax: Vec3,
             rho: Vec3, saturate: bool, sign: bool, j: Mat, ji: Mat, diagonal: bool, c: Any,
             geo: Any, thrust: float, period: float, substeps: int) -> None:
    """One control period of each state row: the law on the row, then the hold, in place."""
    h = period / substeps
    yt, d1, d2, d3, d4 = (np.empty(17), np.empty(17), np.empty(17), np.empty(17),
                          np.empty(17))
    for i in range(states.shape[0]):
        row = states[i]
        qs = 6 if quad else 0
        g1, g2, g3 = _law(row[qs], row[qs + 1], row[qs + 2], row[qs + 3], row[qs + 4],
                          row[qs + 5], row[qs + 6], kappa, kor, gmax, saturate, sign)
        if quad:
            cmd, _ = _motor_commands(g1, g2, g3, thrust, geo)
            _quad_hold(row, cmd, c, h, substeps, j, ji, diagonal, yt, d1, d2, d3, d4)
        else:
            y = _rigid_hold((row[0], row[1], row[2], row[3], row[4], row[5], row[6]), g1, g2,
                            g3, h, substeps, j, ji, diagonal)
            for m in range(7):
                row[m] = y[m]


def _kernel_args(spec: LoopSpec) -> dict[str, Any]:
    """The plain numbers and tuples the kernels take after the initial states."""
    v, gains = spec.vehicle, spec.gains
    jm = np.asarray(v.inertia_kg_m2, dtype=float)
    geo = v.geometry
    c5, c1 = band_cosines()
    return {
        "hover": geo.hover_speed_rad_s(v.hover_thrust_n), "kappa": gains.kappa,
        "kor": tuple(gains.kappa / r for r in gains.rho_rad_s), "gmax": gains.gamma_max_nm,
        "rho": gains.rho_rad_s, "saturate": spec.saturate, "sign": spec.sign_selection,
        "j": tuple(float(x) for x in jm.ravel()),
        "ji": tuple(float(x) for x in np.linalg.inv(jm).ravel()),
        "diagonal": bool(np.count_nonzero(jm - np.diag(np.diag(jm))) == 0),
        "c": (geo.arm_length_m * geo.thrust_coeff_n_s2, geo.drag_coeff_nm_s2,
              v.rotor_inertia_kg_m2, geo.thrust_coeff_n_s2, 1.0 / v.mass_kg, v.gravity_m_s2,
              1.0 / v.motor_time_constant_s),
        "geo": (geo.thrust_coeff_n_s2, geo.arm_length_m * geo.thrust_coeff_n_s2,
                4.0 * geo.drag_coeff_nm_s2, geo.max_speed_rad_s**2, geo.max_speed_rad_s),
        "thrust": float(v.hover_thrust_n), "period": spec.period_s,
        "substeps": spec.substeps, "steps": spec.steps, "window": spec.window_samples,
        "c5": c5, "c1": c1, "tol": BOUND_TOL_NM,
    }


_RIGID = ("kappa", "kor", "gmax", "rho", "saturate", "sign", "j", "ji", "diagonal", "period",
          "substeps", "steps", "window", "c5", "c1", "tol")
_QUAD = ("hover", "kappa", "kor", "gmax", "rho", "saturate", "sign", "j", "ji", "diagonal",
         "c", "geo", "thrust", "period", "substeps", "steps", "window", "c5", "c1", "tol")
_ADVANCE = ("hover", "kappa", "kor", "gmax", "rho", "saturate", "sign", "j", "ji",
            "diagonal", "c", "geo", "thrust", "period", "substeps")


def run_metrics(spec: LoopSpec, quadrotor: bool, q0: Array, omega0_rad_s: Array,
                backend: str = "numba") -> Array:
    """Per-case figures ``(N, len(COLUMNS))`` of N cases, compiled or numpy reference."""
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not available; choose one of "
                         f"{', '.join(BACKENDS)}")
    q0 = np.ascontiguousarray(q0, dtype=float)
    w0 = np.ascontiguousarray(omega0_rad_s, dtype=float)
    if backend == "numpy":
        return (quadrotor_metrics if quadrotor else rigid_body_metrics)(spec, q0, w0)
    out = np.zeros((q0.shape[0], len(COLUMNS)))
    a = _kernel_args(spec)
    if quadrotor:
        _quad_loop(q0, w0, *(a[k] for k in _QUAD), out)
    else:
        _rigid_loop(q0, w0, *(a[k] for k in _RIGID), out)
    return out


def advance_states(spec: LoopSpec, quadrotor: bool, states: Array) -> Array:
    """One control period of each row of ``states``, compiled.

    Rows are ``(N, 7)`` rigid-body or ``(N, 17)`` quadrotor states (the components of
    :mod:`sitl.rigid_body` and :mod:`sitl.quadrotor`).  The law on the row's true state,
    then the hold: what the Monte Carlo loop does each period, exposed to check it against
    the scalar law and models.
    """
    out = np.array(states, dtype=float, copy=True)
    a = _kernel_args(spec)
    _advance(quadrotor, out, *(a[k] for k in _ADVANCE))
    return out
