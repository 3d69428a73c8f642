"""Dynamics: rigid body (5)-(6), quadrotor (32)-(42) with motor lag, RK4, disturbances."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation
from strategies import unit_quaternions

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from sitl.disturbance import Disturbance, Frame, resultant
from sitl.integrator import renormalise_quaternion, rk4_step
from sitl.quadrotor import Quadrotor
from sitl.rigid_body import RigidBody

VEHICLE = load_vehicle()
QUAD = Quadrotor(VEHICLE)
J_PAPER = np.array(VEHICLE.inertia_kg_m2)
J_FULL = np.array([[8.28e-3, 1.5e-3, -1.0e-3], [1.5e-3, 9.0e-3, 2.0e-3],
                   [-1.0e-3, 2.0e-3, 15.7e-3]])
S_HOVER = VEHICLE.geometry.hover_speed_rad_s(VEHICLE.hover_thrust_n)
H_DEFAULT = VEHICLE.control_period_s / VEHICLE.physics_substeps  # 1/76/2 s

vec = st.tuples(*[st.floats(-20.0, 20.0)] * 3)
small_vec = st.tuples(*[st.floats(-0.5, 0.5)] * 3)
rotor_speeds = st.tuples(*[st.floats(0.0, 260.0)] * 4)




@st.composite
def spd_inertias(draw: st.DrawFn) -> np.ndarray:
    a = np.array([[draw(st.floats(-0.1, 0.1)) for _ in range(3)] for _ in range(3)])
    d = [draw(st.floats(1e-3, 0.05)) for _ in range(3)]
    return 0.01 * a @ a.T + np.diag(d)


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# --- rigid body ---------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(unit_quaternions(), vec, small_vec, st.one_of(spd_inertias(), st.just(J_PAPER)))
def test_rigid_body_derivative_matches_eq5_eq6(q: tuple, w: tuple, tq: tuple,
                                               j: np.ndarray) -> None:
    body = RigidBody(j)
    f = np.array(body.derivative([*q, *w], tq))
    q0, v, wv = q[0], np.array(q[1:4]), np.array(w)
    xi = np.vstack([-v, q0 * np.eye(3) + skew(v)])  # Xi(q) of (5)
    np.testing.assert_allclose(f[0:4], 0.5 * xi @ wv, atol=1e-13)
    w_dot = np.linalg.solve(j, -np.cross(wv, j @ wv) + np.array(tq))  # (6)
    np.testing.assert_allclose(f[4:7], w_dot, rtol=1e-9, atol=1e-9 * (1 + np.abs(w_dot).max()))


def test_rigid_body_batch() -> None:
    body = RigidBody(J_FULL)
    rng = np.random.default_rng(0)
    qs = rng.normal(size=(4, 5))
    ws = rng.normal(size=(3, 5))
    ts = rng.normal(size=(3, 5)) * 0.1
    batch = body.derivative([*qs, *ws], [*ts])
    for i in range(5):
        single = body.derivative([*qs[:, i], *ws[:, i]], ts[:, i])
        np.testing.assert_allclose([b[i] for b in batch], single, rtol=1e-15, atol=1e-15)


# --- quadrotor ----------------------------------------------------------------------------


def quad_state(q: tuple = quat.IDENTITY, w: tuple = (0.0, 0.0, 0.0),
               s: tuple = (S_HOVER,) * 4, v: tuple = (0.0, 0.0, 0.0)) -> list[float]:
    return [0.0, 0.0, -10.0, *v, *q, *w, *s]


def test_quadrotor_hover_equilibrium() -> None:
    f = QUAD.derivative(quad_state(), (S_HOVER,) * 4, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(f[0:3], 0.0, atol=0.0)
    np.testing.assert_allclose(f[3:6], 0.0, atol=1e-12)  # g - T/m = 0
    np.testing.assert_allclose(f[6:10], 0.0, atol=0.0)
    np.testing.assert_allclose(f[10:13], 0.0, atol=1e-15)
    np.testing.assert_allclose(f[13:17], 0.0, atol=1e-12)
    g1, g2, g3, thrust = QUAD.rotor_wrench(quad_state())
    assert (g1, g2, g3) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert thrust == pytest.approx(VEHICLE.hover_thrust_n, rel=1e-14)


@settings(max_examples=200, deadline=None)
@given(unit_quaternions(), rotor_speeds, st.tuples(*[st.floats(-2.0, 2.0)] * 3))
def test_quadrotor_translational_eq33(q: tuple, s: tuple, force: tuple) -> None:
    f = QUAD.derivative(quad_state(q=q, s=s, v=(1.0, -2.0, 3.0)), s, (0.0, 0.0, 0.0), force)
    np.testing.assert_allclose(f[0:3], (1.0, -2.0, 3.0), atol=0.0)  # (32)
    thrust = VEHICLE.geometry.thrust_coeff_n_s2 * sum(x * x for x in s)
    r = Rotation.from_quat(q, scalar_first=True).as_matrix()  # body -> NED = C(q)^T
    m = VEHICLE.mass_kg
    expected = np.array([0.0, 0.0, VEHICLE.gravity_m_s2]) - thrust / m * r @ [0.0, 0.0, 1.0] \
        + np.array(force) / m
    np.testing.assert_allclose(f[3:6], expected, atol=1e-12)


def test_quadrotor_tilted_thrust_direction() -> None:
    # Roll right 30 deg at hover thrust: the thrust (along -z_b) pushes East (+y), up less.
    q = tuple(quat.from_euler_zyx(math.radians(30.0), 0.0, 0.0))
    f = QUAD.derivative(quad_state(q=q), (S_HOVER,) * 4, (0, 0, 0), (0, 0, 0))
    g = VEHICLE.gravity_m_s2
    assert f[4] == pytest.approx(g * math.sin(math.radians(30.0)), rel=1e-12)
    assert f[5] == pytest.approx(g * (1.0 - math.cos(math.radians(30.0))), rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(unit_quaternions(), vec, rotor_speeds, small_vec)
def test_quadrotor_rotational_eq35(q: tuple, w: tuple, s: tuple, text: tuple) -> None:
    y = quad_state(q=q, w=w, s=s)
    f = QUAD.derivative(y, s, text, (0.0, 0.0, 0.0))
    gamma = np.array(QUAD.rotor_wrench(y)[0:3])
    wv = np.array(w)
    jr = VEHICLE.rotor_inertia_kg_m2
    # gyroscopic couple of the rotors' momentum h = -J_r (s1 - s2 + s3 - s4) e3
    h = -jr * (s[0] - s[1] + s[2] - s[3]) * np.array([0.0, 0.0, 1.0])
    rhs = -np.cross(wv, J_PAPER @ wv) - np.cross(wv, h) + gamma + np.array(text)
    np.testing.assert_allclose(f[10:13], np.linalg.solve(J_PAPER, rhs), rtol=1e-9,
                               atol=1e-9)
    np.testing.assert_allclose(f[6:10], quat.kinematics(q, w), atol=1e-15)


@settings(max_examples=300, deadline=None)
@given(unit_quaternions(), vec, rotor_speeds, small_vec)
def test_gyroscopic_term_does_no_work_eq45(q: tuple, w: tuple, s: tuple, text: tuple) -> None:
    # 1/2 d/dt omega^T J omega = omega^T (Gamma + Gamma_ext): omega^T Gamma_G = 0 (45).
    y = quad_state(q=q, w=w, s=s)
    f = QUAD.derivative(y, s, text, (0.0, 0.0, 0.0))
    wv = np.array(w)
    power = float(wv @ J_PAPER @ np.array(f[10:13]))
    gamma = np.array(QUAD.rotor_wrench(y)[0:3]) + np.array(text)
    scale = 1e-12 * (1.0 + np.linalg.norm(wv) ** 3 * 0.02 + np.linalg.norm(wv))
    assert power == pytest.approx(float(wv @ gamma), abs=scale)


def test_gyroscopic_term_is_present() -> None:
    # With unequal spins the couple changes omega_dot (so the energy test above is not void).
    s = (250.0, 150.0, 250.0, 150.0)
    y = quad_state(w=(2.0, -1.0, 0.5), s=s)
    with_gyro = QUAD.derivative(y, s, (0, 0, 0), (0, 0, 0))
    no_rotor_inertia = Quadrotor(dataclasses.replace(VEHICLE, rotor_inertia_kg_m2=0.0))
    without = no_rotor_inertia.derivative(y, s, (0, 0, 0), (0, 0, 0))
    spin = VEHICLE.rotor_inertia_kg_m2 * (s[0] - s[1] + s[2] - s[3])
    diff = np.array(with_gyro[10:13]) - np.array(without[10:13])
    # -Gamma_G = J_r (s1 - s2 + s3 - s4) (omega x e3) = spin (w2, -w1, 0)
    np.testing.assert_allclose(diff, np.linalg.solve(J_PAPER, spin * np.array([-1.0, -2.0, 0.0])),
                               rtol=1e-9)
    assert abs(diff).max() > 1.0


def test_motor_first_order_lag() -> None:
    tau = VEHICLE.motor_time_constant_s
    s0, cmd = 100.0, 250.0
    y = quad_state(s=(s0,) * 4)
    f = QUAD.derivative(y, (cmd,) * 4, (0, 0, 0), (0, 0, 0))
    np.testing.assert_allclose(f[13:17], (cmd - s0) / tau, rtol=1e-14)
    h = tau / 300.0
    for _ in range(300):  # integrate for one time constant
        y = rk4_step(QUAD.derivative, y, h, (cmd,) * 4, (0, 0, 0), (0, 0, 0))
    expected = cmd + (s0 - cmd) * math.exp(-1.0)
    np.testing.assert_allclose(y[13:17], expected, rtol=1e-9)


# --- integration --------------------------------------------------------------------------


def test_rk4_is_fourth_order() -> None:
    def f(y: list, lam: float) -> list:
        return [lam * y[0], -y[2], y[1]]

    def err(h: float) -> float:
        y = [1.0, 1.0, 0.0]
        for _ in range(round(1.0 / h)):
            y = rk4_step(f, y, h, -1.3)
        return abs(y[0] - math.exp(-1.3)) + abs(y[1] - math.cos(1.0)) + abs(y[2] - math.sin(1.0))

    ratio = err(0.02) / err(0.01)
    assert 14.0 < ratio < 18.0  # 2^4


def test_rk4_batch_components() -> None:
    body = RigidBody(J_FULL)
    rng = np.random.default_rng(1)
    qs = rng.normal(size=(4, 3))
    qs /= np.linalg.norm(qs, axis=0)
    ws = rng.normal(size=(3, 3))
    y = renormalise_quaternion(rk4_step(body.derivative, [*qs, *ws], 0.01, (0.01, 0.0, 0.0)), 0)
    for i in range(3):
        yi = renormalise_quaternion(
            rk4_step(body.derivative, [*qs[:, i], *ws[:, i]], 0.01, (0.01, 0.0, 0.0)), 0)
        np.testing.assert_allclose([c[i] for c in y], yi, rtol=1e-14, atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(-100.0, 100.0)] * 4), st.integers(0, 5))
def test_renormalise_quaternion(q: tuple, start: int) -> None:
    assume(math.sqrt(sum(c * c for c in q)) > 1e-3)
    y = [0.5] * start + list(q) + [7.0]
    out = renormalise_quaternion(y, start)
    assert out is y  # in place
    assert quat.norm(out[start:start + 4]) == pytest.approx(1.0, abs=1e-15)
    assert out[:start] == [0.5] * start and out[-1] == 7.0
    n = math.sqrt(sum(c * c for c in q))
    np.testing.assert_allclose(out[start:start + 4], np.array(q) / n, rtol=1e-15)


def geodesic(p: np.ndarray, q: np.ndarray) -> float:
    q = q / np.linalg.norm(q)
    return float(quat.geodesic_angle_rad(quat.error(tuple(p), tuple(q))))


RIGID_TUMBLE = [(J_PAPER, (6.0, -5.0, 4.0)), (J_FULL, (-3.0, 7.0, 5.0))]


@pytest.mark.parametrize(("j", "w0"), RIGID_TUMBLE, ids=["diagonal", "full"])
def test_rk4_rigid_body_against_dop853(j: np.ndarray, w0: tuple) -> None:
    # Tumbling (|omega| ~ 9 rad/s, beyond the gyro-saturation scenario) under constant torque
    # for 5 s at the vehicle's step h = 1/76 s (one RK4 step per control period).  Observed:
    # 1.6e-5 rad (2e-7 rad at h = 1/152, the 16x of a 4th-order method).  Bound 1e-4 rad,
    # while a 2nd-order method at this step would be ~1e-2 rad off.
    body = RigidBody(j)
    tq = (0.01, -0.02, 0.005)
    y0 = [*quat.from_euler_zyx(0.3, -0.2, 1.0), *w0]
    n = round(5.0 / H_DEFAULT)
    ts = np.arange(n + 1) * H_DEFAULT
    ref = solve_ivp(lambda t, y: body.derivative(y, tq), (0.0, ts[-1]), y0, method="DOP853",
                    rtol=1e-12, atol=1e-12, t_eval=ts)
    assert ref.success
    y = list(y0)
    worst = 0.0
    for k in range(n):
        y = renormalise_quaternion(rk4_step(body.derivative, y, H_DEFAULT, tq), 0)
        worst = max(worst, geodesic(np.array(y[0:4]), ref.y[0:4, k + 1]))
    assert worst < 1e-4
    np.testing.assert_allclose(y[4:7], ref.y[4:7, -1], atol=1e-4)


def test_rk4_quadrotor_against_dop853() -> None:
    # Quadrotor tumbling with unequal rotor speeds that still relax (tau = 30 ms, h/tau =
    # 0.44), external torque and force.  Observed at h = 1/76 s: attitude 1.1e-5 rad over 5 s
    # (2e-7 rad at h = 1/152).  Bound 1e-4 rad.
    cmd = (S_HOVER * 1.05, S_HOVER * 0.97, S_HOVER * 1.02, S_HOVER * 0.99)
    text, fext = (0.001, 0.0, -0.002), (0.1, 0.0, 0.0)
    y0 = quad_state(q=tuple(quat.from_euler_zyx(0.3, -0.2, 1.0)), w=(5.0, -4.0, 6.0),
                    s=(S_HOVER, 0.9 * S_HOVER, 1.1 * S_HOVER, S_HOVER))
    n = round(5.0 / H_DEFAULT)
    ts = np.arange(n + 1) * H_DEFAULT
    ref = solve_ivp(lambda t, y: QUAD.derivative(y, cmd, text, fext), (0.0, ts[-1]), y0,
                    method="DOP853", rtol=1e-12, atol=1e-12, t_eval=ts)
    assert ref.success
    y = list(y0)
    worst = 0.0
    for k in range(n):
        y = renormalise_quaternion(rk4_step(QUAD.derivative, y, H_DEFAULT, cmd, text, fext),
                                   Quadrotor.Q_START)
        worst = max(worst, geodesic(np.array(y[6:10]), ref.y[6:10, k + 1]))
    assert worst < 1e-4
    np.testing.assert_allclose(y[10:13], ref.y[10:13, -1], atol=1e-4)
    np.testing.assert_allclose(y[13:17], ref.y[13:17, -1], atol=1e-6)
    np.testing.assert_allclose(y[0:6], ref.y[0:6, -1], atol=1e-4)


def test_quaternion_norm_drift_after_10k_steps() -> None:
    body = RigidBody(J_FULL)
    y = [*quat.from_euler_zyx(0.3, -0.2, 1.0), 3.0, -2.0, 5.0]
    raw = list(y)
    for _ in range(10_000):
        y = renormalise_quaternion(rk4_step(body.derivative, y, H_DEFAULT, (0.01, 0.0, 0.0)), 0)
        raw = rk4_step(body.derivative, raw, H_DEFAULT, (0.01, 0.0, 0.0))
    assert abs(1.0 - quat.norm(y[0:4])) < 1e-12
    # without renormalisation RK4 drifts (observed ~1e-8): the renormalisation is what holds it
    assert abs(1.0 - quat.norm(raw[0:4])) > abs(1.0 - quat.norm(y[0:4]))


# --- disturbances -------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(unit_quaternions(), small_vec, vec)
def test_disturbance_frames(q: tuple, torque: tuple, force: tuple) -> None:
    c = quat.dcm(q)
    world = Disturbance(start_s=1.0, duration_s=2.0, torque_nm=torque, force_n=force,
                        frame=Frame.WORLD)
    tb, fn = resultant([world], 1.5, q)
    np.testing.assert_allclose(tb, c @ np.array(torque), atol=1e-12)  # NED torque -> body
    np.testing.assert_allclose(fn, force, atol=0.0)
    body = Disturbance(start_s=1.0, duration_s=2.0, torque_nm=torque, force_n=force,
                       frame=Frame.BODY)
    tb, fn = resultant([body], 1.5, q)
    np.testing.assert_allclose(tb, torque, atol=0.0)
    np.testing.assert_allclose(fn, c.T @ np.array(force), atol=1e-12)  # body force -> NED
    tb, fn = resultant([body, world], 2.0, q)
    np.testing.assert_allclose(tb, np.array(torque) + c @ np.array(torque), atol=1e-12)


def test_disturbance_active_window() -> None:
    d = Disturbance(start_s=5.0, duration_s=0.25, torque_nm=(0.0, 0.0, 0.3))
    assert not d.active(4.999)
    assert d.active(5.0)
    assert d.active(5.2499)
    assert not d.active(5.25)
    for t, expected in ((4.9, 0.0), (5.0, 0.3), (5.1, 0.3), (5.25, 0.0), (9.0, 0.0)):
        tb, fn = resultant([d], t, quat.IDENTITY)
        assert tb == (0.0, 0.0, expected) and fn == (0.0, 0.0, 0.0)
    assert resultant([], 1.0, quat.IDENTITY) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert not Disturbance(start_s=1.0, duration_s=0.0).active(1.0)


def test_world_torque_about_down_is_yaw_when_level_and_roll_when_rolled_90() -> None:
    d = Disturbance(start_s=0.0, duration_s=1.0, torque_nm=(0.0, 0.0, 0.2), frame=Frame.WORLD)
    tb, _ = resultant([d], 0.5, quat.IDENTITY)
    np.testing.assert_allclose(tb, (0.0, 0.0, 0.2), atol=1e-15)
    rolled = tuple(quat.from_euler_zyx(math.pi / 2, 0.0, 0.0))  # body y points down
    tb, _ = resultant([d], 0.5, rolled)
    np.testing.assert_allclose(tb, (0.0, 0.2, 0.0), atol=1e-15)


@pytest.mark.parametrize(
    "kwargs",
    [dict(start_s=math.nan, duration_s=1.0), dict(start_s=0.0, duration_s=-1.0),
     dict(start_s=0.0, duration_s=1.0, torque_nm=(0.0, math.inf, 0.0)),
     dict(start_s=0.0, duration_s=1.0, force_n=(0.0, 0.0))],
)
def test_disturbance_validation(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        Disturbance(**kwargs)
