"""``sitl simulate`` on a compiled kernel (numba): the same closed loop, about 100x faster.

:func:`simulate_kernel` flies the cases :func:`kernel_supported` accepts with the
arithmetic of :func:`sitl.simulation.simulate`, in the same order, on scalars:

* the AHRS of :mod:`sitl.ahrs` (attitude noise ``q (x) exp(delta / 2)``, rate noise and
  bias, gyro saturation, latency, float32); the noise is drawn before the loop with the
  numpy Generator calls the AHRS makes (blocks of ``(1024, 6)`` standard normals, scaled),
  so a seed gives the same samples on both paths;
* the law of :mod:`autopilot.law` (eqs. (11)/(26)/(28), or (31) unbounded) with the error
  quaternion (7) for a :class:`~sitl.scenarios.Reference` (the reference quaternions are
  computed before the loop, vectorised);
* the allocation of :meth:`airframe.mixer.QuadrotorGeometry.allocate` and the normalised
  motor commands (:func:`sitl.kernels._motor_commands`);
* the disturbances of :mod:`sitl.disturbance` (body or NED axes, MAVLink's microsecond
  start rule), the models of :mod:`sitl.quadrotor` (32)-(42) and :mod:`sitl.rigid_body`
  (5)-(6) in renormalised RK4 (:mod:`sitl.integrator`), the ground of :mod:`sitl.ground`.

Everything else (profiles, hold-height, the test stand, other laws) stays on the Python
loop.  The results agree with it to 1e-12 on every Trajectory array (a unit test); on the
five built-in scenarios they are bit for bit the same (the squares of the rotor speeds are
taken with ``pow`` as the mixer's ``s ** 2``, not folded to ``s * s``).  A period of 0 s
(a division by zero on the Python loop) stays there.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import NDArray

from airframe.vehicle import Vehicle
from autopilot.law import AttitudeLaw, BoundedLaw, UnboundedLaw
from sitl.disturbance import HALF_US_S, Disturbance, Frame
from sitl.kernels import AVAILABLE, _allocate, _jit
from sitl.kernels import _attitude as _attitude_of
from sitl.plant import Model, Plant
from sitl.scenarios import Reference, Scenario

Array = NDArray[np.float64]

#: Columns of a trajectory row: t, q, omega, q_ref, q_meas, omega_meas, demand, gamma,
#: applied, disturbance, fault, motor commands, rotor speeds, position.
WIDTHS = (1, 4, 3, 4, 4, 3, 3, 3, 3, 3, 1, 4, 4, 3)
_NOISE_BLOCK = 1024  # sitl.ahrs._BLOCK
_Q, _QREF, _MEAS, _DEMAND, _GAMMA, _APPLIED, _DIST, _FAULT, _CMDS, _ROTORS, _POS = (
    1, 8, 12, 19, 22, 25, 28, 31, 32, 36, 40)


def kernel_supported(scenario: Scenario, law: AttitudeLaw, model: Model) -> bool:
    """True when :func:`simulate_kernel` flies this case exactly (see the module docstring)."""
    return (AVAILABLE and type(law) in (BoundedLaw, UnboundedLaw)
            and type(scenario.reference) is Reference and scenario.reference.period_s != 0.0
            and not scenario.test_stand
            and model in (Model.QUADROTOR, Model.RIGID_BODY))


def reference_quaternions(reference: Reference, t_s: Array) -> Array:
    """``reference.quaternion(t)`` for every ``t`` (``(N, 4)``), vectorised."""
    o = np.asarray(reference.offset_deg, dtype=float)
    a = np.asarray(reference.amplitude_deg, dtype=float)
    if math.isfinite(reference.period_s):
        phase = np.sin(2.0 * math.pi * (t_s - reference.start_s) / reference.period_s)
    else:
        phase = np.zeros_like(t_s)
    euler = o[None, :] + a[None, :] * phase[:, None]
    euler[t_s < reference.start_s] = 0.0
    h = 0.5 * (euler * (math.pi / 180.0))
    cr, sr = np.cos(h[:, 0]), np.sin(h[:, 0])
    cp, sp = np.cos(h[:, 1]), np.sin(h[:, 1])
    cy, sy = np.cos(h[:, 2]), np.sin(h[:, 2])
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)


def ahrs_noise(plant: Plant, samples: int) -> Array:
    """The AHRS noise ``(samples, 6)`` the plant's AHRS would draw (empty when noiseless)."""
    p = plant.ahrs_params
    att, rate = math.radians(p.attitude_noise_deg), math.radians(p.rate_noise_deg_s)
    if not (att > 0.0 or rate > 0.0):
        return np.zeros((0, 6))
    rng = np.random.default_rng(plant.seed)
    blocks = []
    for _ in range(-(-samples // _NOISE_BLOCK)):
        block = rng.standard_normal((_NOISE_BLOCK, 6))
        block[:, :3] *= att
        block[:, 3:] *= rate
        blocks.append(block)
    return np.concatenate(blocks)[:samples]


def _disturbance_table(disturbances: tuple[Disturbance, ...]) -> Array:
    """Rows ``start - 0.5 us, duration, torque (3), force (3), world`` for the kernel."""
    rows = [(d.start_s - HALF_US_S, d.duration_s, *d.torque_nm, *d.force_n,
             1.0 if d.frame is Frame.WORLD else 0.0) for d in disturbances]
    return np.array(rows, dtype=float).reshape(len(rows), 9)


def simulate_kernel(scenario: Scenario, law: AttitudeLaw, vehicle: Vehicle, plant: Plant,
                    steps: int, thrust_n: float) -> tuple[Array, float]:
    """The trajectory rows ``(steps + 1, 43)`` (:data:`WIDTHS`) and the wall time (s).

    ``plant`` is the freshly built plant of :func:`sitl.simulation.simulate` (initial state,
    AHRS parameters, seed), ``thrust_n`` the collective thrust (N); the caller checked
    :func:`kernel_supported`.
    """
    wall0 = time.perf_counter()
    geo = vehicle.geometry
    p = plant.ahrs_params
    reference = scenario.reference
    t_s = np.arange(steps + 1) * plant.period_s
    identity = reference.is_identity
    q_ref = np.tile((1.0, 0.0, 0.0, 0.0), (steps + 1, 1)) if identity \
        else reference_quaternions(reference, t_s)  # type: ignore[arg-type]
    j = np.asarray(vehicle.inertia_kg_m2, dtype=float)
    jinv = np.linalg.inv(j)
    diagonal = bool(np.count_nonzero(j - np.diag(np.diag(j))) == 0)
    b = geo.thrust_coeff_n_s2
    db = geo.arm_length_m * b
    consts = np.array([db, geo.drag_coeff_nm_s2, vehicle.rotor_inertia_kg_m2, b,
                       1.0 / vehicle.mass_kg, vehicle.gravity_m_s2,
                       1.0 / vehicle.motor_time_constant_s, 2.0])
    g = law.gains
    k = g.kappa
    r1, r2, r3 = g.rho_rad_s
    law_c = np.array([k, k / r1, k / r2, k / r3, *g.gamma_max_nm])
    ahrs_c = np.array([*(math.radians(x) for x in p.rate_bias_deg_s),
                       *(math.radians(x) for x in p.rate_range_deg_s)])
    geo_c = np.array([b, db, 4.0 * geo.drag_coeff_nm_s2, geo.max_speed_rad_s ** 2,
                      geo.max_speed_rad_s])
    out = np.empty((steps + 1, sum(WIDTHS)))
    _loop(np.array(plant.state, dtype=float), plant.quadrotor, t_s, q_ref, not identity,
          ahrs_noise(plant, steps + 1), ahrs_c, p.latency_samples, p.float32,
          law_c, type(law) is BoundedLaw, law.sign_selection, geo_c,
          thrust_n, vehicle.hover_thrust_n, _disturbance_table(scenario.disturbances), consts,
          j.ravel().copy(), jinv.ravel().copy(), diagonal,
          plant.period_s / vehicle.physics_substeps, vehicle.physics_substeps, out)
    return out, time.perf_counter() - wall0


@_jit
def _round32(x: float) -> float:
    return float(np.float32(x))


@_jit
def _measure(y: Array, iq: int, noise: Array, k: int, ahrs_c: Array, float32: bool,
             m: Array) -> None:
    """:meth:`sitl.ahrs.Ahrs.measure` of the true state into ``m`` (7,)."""
    q0, q1, q2, q3 = y[iq], y[iq + 1], y[iq + 2], y[iq + 3]
    w1, w2, w3 = y[iq + 4], y[iq + 5], y[iq + 6]
    if noise.shape[0] > 0:
        d1, d2, d3 = noise[k, 0], noise[k, 1], noise[k, 2]
        angle = math.sqrt(d1 * d1 + d2 * d2 + d3 * d3)
        if angle > 0.0:
            s = math.sin(0.5 * angle) / angle
            p0, p1, p2, p3 = math.cos(0.5 * angle), d1 * s, d2 * s, d3 * s
            q0, q1, q2, q3 = (q0 * p0 - q1 * p1 - q2 * p2 - q3 * p3,
                              q0 * p1 + q1 * p0 + q2 * p3 - q3 * p2,
                              q0 * p2 - q1 * p3 + q2 * p0 + q3 * p1,
                              q0 * p3 + q1 * p2 - q2 * p1 + q3 * p0)
        w1, w2, w3 = w1 + noise[k, 3], w2 + noise[k, 4], w3 + noise[k, 5]
    inv = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    w1, w2, w3 = w1 + ahrs_c[0], w2 + ahrs_c[1], w3 + ahrs_c[2]
    r1, r2, r3 = ahrs_c[3], ahrs_c[4], ahrs_c[5]
    m[0], m[1], m[2], m[3] = q0 * inv, q1 * inv, q2 * inv, q3 * inv
    m[4], m[5], m[6] = min(max(w1, -r1), r1), min(max(w2, -r2), r2), min(max(w3, -r3), r3)
    if float32:
        for i in range(7):
            m[i] = _round32(m[i])


@_jit
def _law(m: Array, qd: Array, with_ref: bool, c: Array, saturate: bool, sign: bool,
         row: Array) -> None:
    """:meth:`autopilot.law._QuaternionPD.torque` into ``row``: demand, gamma and fault."""
    q0, q1, q2, q3 = m[0], m[1], m[2], m[3]
    w1, w2, w3 = m[4], m[5], m[6]
    fault = False
    if with_ref:
        d0, d1, d2, d3 = qd[0], qd[1], qd[2], qd[3]
        if not (math.isfinite(d0) and math.isfinite(d1) and math.isfinite(d2)
                and math.isfinite(d3)):
            fault = True
        q0, q1, q2, q3 = (d0 * q0 + d1 * q1 + d2 * q2 + d3 * q3,
                          d0 * q1 - d1 * q0 - d2 * q3 + d3 * q2,
                          d0 * q2 + d1 * q3 - d2 * q0 - d3 * q1,
                          d0 * q3 - d1 * q2 + d2 * q1 - d3 * q0)
    if fault or not (math.isfinite(q0) and math.isfinite(q1) and math.isfinite(q2)
                     and math.isfinite(q3) and math.isfinite(w1) and math.isfinite(w2)
                     and math.isfinite(w3)):
        for i in range(3):
            row[_DEMAND + i] = math.nan
            row[_GAMMA + i] = 0.0
        row[_FAULT] = 1.0
        return
    k = c[0]
    if sign and q0 < 0.0:
        k = -k
    u1 = -(c[1] * w1 + k * q1)
    u2 = -(c[2] * w2 + k * q2)
    u3 = -(c[3] * w3 + k * q3)
    row[_DEMAND], row[_DEMAND + 1], row[_DEMAND + 2] = u1, u2, u3
    row[_FAULT] = 0.0
    if not saturate:
        row[_GAMMA], row[_GAMMA + 1], row[_GAMMA + 2] = u1, u2, u3
        return
    g1, g2, g3 = c[4], c[5], c[6]
    row[_GAMMA] = g1 if u1 > g1 else (-g1 if u1 < -g1 else u1)
    row[_GAMMA + 1] = g2 if u2 > g2 else (-g2 if u2 < -g2 else u2)
    row[_GAMMA + 2] = g3 if u3 > g3 else (-g3 if u3 < -g3 else u3)


@_jit
def _disturbance(table: Array, t: float, y: Array, iq: int, tf: Array) -> None:
    """:func:`sitl.disturbance.resultant` into ``tf`` (body torque, NED force)."""
    tx = ty = tz = fx = fy = fz = 0.0
    q0, q1, q2, q3 = y[iq], y[iq + 1], y[iq + 2], y[iq + 3]
    for i in range(table.shape[0]):
        start = table[i, 0]
        if not (start <= t < start + table[i, 1]):
            continue
        if table[i, 8] == 0.0:  # body torque, body force turned to NED: C(q)^T v
            a1, a2, a3 = table[i, 2], table[i, 3], table[i, 4]
            x, yy, z = table[i, 5], table[i, 6], table[i, 7]
            p1, p2, p3 = -q1, -q2, -q3
            ex, ey, ez = 2.0 * (p2 * z - p3 * yy), 2.0 * (p3 * x - p1 * z), \
                2.0 * (p1 * yy - p2 * x)
            b1 = x - q0 * ex + (p2 * ez - p3 * ey)
            b2 = yy - q0 * ey + (p3 * ex - p1 * ez)
            b3 = z - q0 * ez + (p1 * ey - p2 * ex)
        else:  # NED torque turned to body: C(q) v, NED force
            x, yy, z = table[i, 2], table[i, 3], table[i, 4]
            ex, ey, ez = 2.0 * (q2 * z - q3 * yy), 2.0 * (q3 * x - q1 * z), \
                2.0 * (q1 * yy - q2 * x)
            a1 = x - q0 * ex + (q2 * ez - q3 * ey)
            a2 = yy - q0 * ey + (q3 * ex - q1 * ez)
            a3 = z - q0 * ez + (q1 * ey - q2 * ex)
            b1, b2, b3 = table[i, 5], table[i, 6], table[i, 7]
        tx, ty, tz = tx + a1, ty + a2, tz + a3
        fx, fy, fz = fx + b1, fy + b2, fz + b3
    tf[0], tf[1], tf[2], tf[3], tf[4], tf[5] = tx, ty, tz, fx, fy, fz


@_jit
def _attitude(y: Array, iq: int, t1: float, t2: float, t3: float, j: Array, ji: Array,
              diagonal: bool, d: Array) -> None:
    """:meth:`sitl.rigid_body.RigidBody.attitude_derivative` into ``d[iq:iq + 7]``."""
    out = _attitude_of(y[iq], y[iq + 1], y[iq + 2], y[iq + 3], y[iq + 4], y[iq + 5],
                       y[iq + 6], t1, t2, t3, j, ji, diagonal)
    for i in range(7):
        d[iq + i] = out[i]


@_jit
def _rhs(y: Array, quad: bool, cmd: Array, tf: Array, c: Array, j: Array, ji: Array,
         diagonal: bool, d: Array) -> None:
    """The quadrotor's (32)-(42) or the rigid body's (5)-(6) right-hand side into ``d``.

    :meth:`sitl.quadrotor.Quadrotor.derivative` (``cmd`` the rotor speed commands, ``tf``
    the external torque and force) or :meth:`sitl.rigid_body.RigidBody.derivative` (``cmd``
    the body torque, the external one included).
    """
    if not quad:
        _attitude(y, 0, cmd[0], cmd[1], cmd[2], j, ji, diagonal, d)
        return
    db, kd, jr, b, inv_m, g, inv_tau = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    q0, q1, q2, q3 = y[6], y[7], y[8], y[9]
    w1, w2 = y[10], y[11]
    s1, s2, s3, s4 = y[13], y[14], y[15], y[16]
    r1, r2, r3, r4 = s1 * s1, s2 * s2, s3 * s3, s4 * s4
    spin = jr * (s1 - s2 + s3 - s4)
    t1 = db * (r2 - r4) + tf[0] + spin * w2
    t2 = db * (r1 - r3) + tf[1] - spin * w1
    t3 = kd * (r1 - r2 + r3 - r4) + tf[2]
    tm = b * (r1 + r2 + r3 + r4) * inv_m
    d[0], d[1], d[2] = y[3], y[4], y[5]
    d[3] = -tm * 2.0 * (q1 * q3 + q0 * q2) + tf[3] * inv_m
    d[4] = -tm * 2.0 * (q2 * q3 - q0 * q1) + tf[4] * inv_m
    d[5] = g - tm * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) + tf[5] * inv_m
    _attitude(y, 6, t1, t2, t3, j, ji, diagonal, d)
    d[13] = (cmd[0] - s1) * inv_tau
    d[14] = (cmd[1] - s2) * inv_tau
    d[15] = (cmd[2] - s3) * inv_tau
    d[16] = (cmd[3] - s4) * inv_tau


@_jit
def _advance(y: Array, quad: bool, cmd: Array, tf: Array, c: Array, j: Array, ji: Array,
             diagonal: bool, h: float, substeps: int, work: Array) -> None:
    """:meth:`sitl.plant.Plant.advance`: ``substeps`` renormalised RK4 steps, in place."""
    n = y.shape[0]
    iq = 6 if quad else 0
    hh = 0.5 * h
    h6 = h / 6.0
    yt, d1, d2, d3, d4 = work[0, :n], work[1, :n], work[2, :n], work[3, :n], work[4, :n]
    for _ in range(substeps):
        _rhs(y, quad, cmd, tf, c, j, ji, diagonal, d1)
        for i in range(n):
            yt[i] = y[i] + hh * d1[i]
        _rhs(yt, quad, cmd, tf, c, j, ji, diagonal, d2)
        for i in range(n):
            yt[i] = y[i] + hh * d2[i]
        _rhs(yt, quad, cmd, tf, c, j, ji, diagonal, d3)
        for i in range(n):
            yt[i] = y[i] + h * d3[i]
        _rhs(yt, quad, cmd, tf, c, j, ji, diagonal, d4)
        for i in range(n):
            y[i] = y[i] + h6 * (d1[i] + 2.0 * (d2[i] + d3[i]) + d4[i])
        inv = (y[iq] * y[iq] + y[iq + 1] * y[iq + 1] + y[iq + 2] * y[iq + 2]
               + y[iq + 3] * y[iq + 3]) ** -0.5
        for i in range(iq, iq + 4):
            y[i] = y[i] * inv


@_jit
def _ground(y: Array, rest: Array, on_ground: bool, c: Array, weight_n: float) -> bool:
    """:func:`sitl.ground.contact` after a period, in place; returns the new on-ground flag."""
    if not on_ground:
        if not y[2] > 0.0:
            return False
        q0, q1, q2, q3 = y[6], y[7], y[8], y[9]
        yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
        rest[0], rest[1] = y[0], y[1]
        for i in range(2, 13):
            rest[i] = 0.0
        rest[6], rest[9] = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        for i in range(13):
            y[i] = rest[i]
        return True
    s1, s2, s3, s4 = y[13], y[14], y[15], y[16]
    two = c[7]  # pow(s, 2.0) as the mixer's, see _loop
    thrust = c[3] * (s1 ** two + s2 ** two + s3 ** two + s4 ** two)
    if thrust > weight_n and y[2] <= 0.0:
        return False
    for i in range(13):
        y[i] = rest[i]
    return True


@_jit
def _loop(y: Array, quad: bool, t_s: Array, q_ref: Array, with_ref: bool, noise: Array,
          ahrs_c: Array, latency: int, float32: bool, law_c: Array, saturate: bool,
          sign: bool, geo: Array, thrust_n: float, weight_n: float, table: Array, c: Array,
          j: Array, ji: Array, diagonal: bool, h: float, substeps: int, out: Array) -> None:
    """The loop of :func:`sitl.simulation.simulate`, one row of ``out`` per sample."""
    steps = t_s.shape[0] - 1
    iq = 6 if quad else 0
    meas = np.empty((steps + 1, 7))
    tf = np.zeros(6)
    cmd = np.zeros(4)
    work = np.empty((5, 17))
    rest = np.zeros(13)
    on_ground = False
    db, kd = c[0], c[1]
    smax = geo[4]
    inv = 1.0 / smax
    gt = (geo[0], geo[1], geo[2], geo[3], geo[4])
    for k in range(steps + 1):
        row = out[k]
        t = t_s[k]
        _measure(y, iq, noise, k, ahrs_c, float32, meas[k])
        m = meas[max(0, k - latency)]
        _disturbance(table, t, y, iq, tf)
        _law(m, q_ref[k], with_ref, law_c, saturate, sign, row)
        row[0] = t
        for i in range(7):
            row[_Q + i] = y[iq + i]
            row[_MEAS + i] = m[i]
        for i in range(4):
            row[_QREF + i] = q_ref[k, i]
        for i in range(3):
            row[_DIST + i] = tf[i]
        if quad:
            # AttitudeController.step: allocate, commands sqrt(s^2) / s_max; then the
            # speeds they command (speeds_from_commands) and the rotors' torque now (42).
            a1, a2, a3, a4, _ = _allocate(row[_GAMMA], row[_GAMMA + 1], row[_GAMMA + 2],
                                          thrust_n, gt)
            sr = (a1, a2, a3, a4)
            for i in range(4):
                u = math.sqrt(sr[i]) * inv
                row[_CMDS + i] = u
                cmd[i] = smax * (u if 0.0 <= u <= 1.0 else (0.0 if not u > 0.0 else 1.0))
                row[_ROTORS + i] = y[13 + i]
            # s ** 2 as the mixer's pow(s, 2.0): the exponent from memory, not folded to s * s
            two = c[7]
            s1, s2, s3, s4 = y[13] ** two, y[14] ** two, y[15] ** two, y[16] ** two
            row[_APPLIED] = db * (s2 - s4)
            row[_APPLIED + 1] = db * (s1 - s3)
            row[_APPLIED + 2] = kd * (s1 - s2 + s3 - s4)
            row[_POS], row[_POS + 1], row[_POS + 2] = y[0], y[1], y[2]
        else:
            for i in range(3):
                row[_APPLIED + i] = row[_GAMMA + i]
                cmd[i] = row[_GAMMA + i] + tf[i]
            for i in range(_CMDS, _POS + 3):
                row[i] = 0.0
        if k == steps:
            break
        _advance(y, quad, cmd, tf, c, j, ji, diagonal, h, substeps, work)
        if quad:
            on_ground = _ground(y, rest, on_ground, c, weight_n)
