"""Quaternion maths of section 2.1 (eqs. (3), (5), (7)) against scipy and first principles.

Convention: scalar first, Hamilton, rotation body FRD -> NED.  scipy's ``Rotation`` with
``scalar_first=True`` and ``as_matrix()`` maps body to NED, so the paper's C(q) = R^T.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from autopilot import quaternion as quat

SETTINGS = settings(max_examples=150, deadline=None)

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_quaternions(draw: st.DrawFn) -> tuple[float, float, float, float]:
    """Random unit quaternions (both signs of q0), away from the zero vector before scaling."""
    v = np.array([draw(finite) for _ in range(4)])
    n = float(np.linalg.norm(v))
    if n < 0.1:
        v = np.array([1.0, 0.0, 0.0, 0.0]) if n == 0.0 else v / n
        n = float(np.linalg.norm(v))
    v = v / n
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))


vectors = st.tuples(*[st.floats(-10.0, 10.0, allow_nan=False)] * 3)
rates = st.tuples(*[st.floats(-20.0, 20.0, allow_nan=False)] * 3)


def rot(q: tuple[float, ...] | np.ndarray) -> Rotation:
    return Rotation.from_quat(np.asarray(q, dtype=float), scalar_first=True)


def same_rotation(p: tuple[float, ...] | np.ndarray, q: tuple[float, ...] | np.ndarray,
                  atol: float = 1e-12) -> bool:
    """True when p and q are the same rotation (q or -q)."""
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    return bool(np.allclose(p, q, atol=atol) or np.allclose(p, -q, atol=atol))


# --- product, conjugate, error ------------------------------------------------------------


@SETTINGS
@given(unit_quaternions(), unit_quaternions())
def test_multiply_matches_scipy_composition(p: tuple, q: tuple) -> None:
    # Hamilton p (x) q is the rotation "first q then p": R(p q) = R(p) R(q).
    pq = quat.multiply(p, q)
    expected = (rot(p) * rot(q)).as_quat(scalar_first=True)
    assert same_rotation(pq, expected)
    np.testing.assert_allclose(rot(pq).as_matrix(), rot(p).as_matrix() @ rot(q).as_matrix(),
                               atol=1e-12)


def test_multiply_basis_elements() -> None:
    one, i, j, k = (1.0, 0, 0, 0), (0, 1.0, 0, 0), (0, 0, 1.0, 0), (0, 0, 0, 1.0)
    assert quat.multiply(i, j) == pytest.approx(k)
    assert quat.multiply(j, k) == pytest.approx(i)
    assert quat.multiply(k, i) == pytest.approx(j)
    assert quat.multiply(j, i) == pytest.approx(tuple(-c for c in k))
    for e in (i, j, k):
        assert quat.multiply(e, e) == pytest.approx((-1.0, 0, 0, 0))
        assert quat.multiply(one, e) == pytest.approx(e)


@SETTINGS
@given(unit_quaternions())
def test_conjugate_is_inverse(q: tuple) -> None:
    qc = quat.conjugate(q)
    assert qc == (q[0], -q[1], -q[2], -q[3])
    np.testing.assert_allclose(quat.multiply(q, qc), quat.IDENTITY, atol=1e-15)
    np.testing.assert_allclose(quat.multiply(qc, q), quat.IDENTITY, atol=1e-15)
    assert same_rotation(qc, rot(q).inv().as_quat(scalar_first=True))


@SETTINGS
@given(unit_quaternions(), unit_quaternions())
def test_error_is_qd_conjugate_times_q(q: tuple, q_d: tuple) -> None:
    qe = quat.error(q, q_d)
    np.testing.assert_allclose(qe, quat.multiply(quat.conjugate(q_d), q), atol=1e-15)


@SETTINGS
@given(unit_quaternions(), unit_quaternions())
def test_error_dcm_relation_eq7(q: tuple, q_d: tuple) -> None:
    # C(qe) = C(q) C(qd)^T: the body attitude relative to the desired frame.
    qe = quat.error(q, q_d)
    np.testing.assert_allclose(quat.dcm(qe), quat.dcm(q) @ quat.dcm(q_d).T, atol=1e-12)
    # ... and scipy: R_e = R_d^-1 R.
    expected = (rot(q_d).inv() * rot(q)).as_quat(scalar_first=True)
    assert same_rotation(qe, expected)


@SETTINGS
@given(unit_quaternions())
def test_error_against_itself_is_identity(q: tuple) -> None:
    np.testing.assert_allclose(quat.error(q, q), quat.IDENTITY, atol=1e-15)
    np.testing.assert_allclose(quat.error(q, quat.IDENTITY), q, atol=0.0)


# --- dcm (3), frame conversions -----------------------------------------------------------


@SETTINGS
@given(unit_quaternions())
def test_dcm_is_paper_eq3_and_scipy_transpose(q: tuple) -> None:
    c = quat.dcm(q)
    q0, v = q[0], np.array(q[1:4])
    skew = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    expected = (q0**2 - v @ v) * np.eye(3) + 2.0 * (np.outer(v, v) - q0 * skew)
    np.testing.assert_allclose(c, expected, atol=1e-15)
    np.testing.assert_allclose(c, rot(q).as_matrix().T, atol=1e-12)
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(c) == pytest.approx(1.0, abs=1e-12)


def test_dcm_of_yaw_90_deg() -> None:
    # Yaw +90 deg: body x (forward) points East; a NED East vector is body +x.
    q = quat.from_euler_zyx(0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(quat.dcm(q) @ [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(quat.body_to_ned(q, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0),
                               atol=1e-15)


@SETTINGS
@given(unit_quaternions(), vectors)
def test_ned_to_body_and_back(q: tuple, v: tuple) -> None:
    vb = quat.ned_to_body(q, v)
    np.testing.assert_allclose(vb, quat.dcm(q) @ np.array(v), atol=1e-12)
    np.testing.assert_allclose(vb, rot(q).inv().apply(v), atol=1e-12)
    vn = quat.body_to_ned(q, v)
    np.testing.assert_allclose(vn, quat.dcm(q).T @ np.array(v), atol=1e-12)
    np.testing.assert_allclose(vn, rot(q).apply(v), atol=1e-12)
    np.testing.assert_allclose(quat.body_to_ned(q, vb), v, atol=1e-12)


# --- kinematics (5) -----------------------------------------------------------------------


def exp_rotation(omega: tuple, dt: float) -> np.ndarray:
    """Quaternion of the rotation by the body rotation vector omega dt (exact)."""
    return Rotation.from_rotvec(np.array(omega) * dt).as_quat(scalar_first=True)


@SETTINGS
@given(unit_quaternions(), rates)
def test_kinematics_is_derivative_of_exact_rotation(q: tuple, w: tuple) -> None:
    # q(t + dt) = q (x) exp(omega dt / 2) for body rates held constant; central difference.
    dt = 1e-5
    ahead = np.array(quat.multiply(q, exp_rotation(w, dt)))
    behind = np.array(quat.multiply(q, exp_rotation(w, -dt)))
    fd = (ahead - behind) / (2.0 * dt)
    # truncation dt^2/6 |q'''| <= 1e-10/6 * (35/2)^3 ~ 1e-7; cancellation ~ 1e-16/dt = 1e-11
    np.testing.assert_allclose(quat.kinematics(q, w), fd, atol=2e-7)
    np.testing.assert_allclose(
        quat.kinematics(q, w), 0.5 * np.array(quat.multiply(q, (0.0, *w))), atol=1e-14
    )


@SETTINGS
@given(unit_quaternions(), rates)
def test_kinematics_preserves_norm_and_matches_xi(q: tuple, w: tuple) -> None:
    qd = np.array(quat.kinematics(q, w))
    assert float(np.dot(qd, q)) == pytest.approx(0.0, abs=1e-13)
    q0, v = q[0], np.array(q[1:4])
    skew = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    xi = np.vstack([-v, q0 * np.eye(3) + skew])  # Xi(q) of eq. (5)
    np.testing.assert_allclose(qd, 0.5 * xi @ np.array(w), atol=1e-14)


# --- Euler angles -------------------------------------------------------------------------

angles = st.floats(-math.pi + 1e-6, math.pi - 1e-6, allow_nan=False)
pitches = st.floats(-1.45, 1.45, allow_nan=False)


def wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


@SETTINGS
@given(angles, pitches, angles)
def test_from_euler_zyx_matches_scipy(roll: float, pitch: float, yaw: float) -> None:
    q = quat.from_euler_zyx(roll, pitch, yaw)
    assert q.shape == (4,)
    expected = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(scalar_first=True)
    assert same_rotation(q, expected)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)


@SETTINGS
@given(angles, pitches, angles)
def test_euler_round_trip(roll: float, pitch: float, yaw: float) -> None:
    back = quat.to_euler_zyx(quat.from_euler_zyx(roll, pitch, yaw))
    np.testing.assert_allclose(wrap(back - np.array([roll, pitch, yaw])), 0.0, atol=1e-9)


@pytest.mark.filterwarnings("ignore:Gimbal lock detected")
@SETTINGS
@given(unit_quaternions())
def test_to_euler_zyx_matches_scipy(q: tuple) -> None:
    r, p, y = quat.to_euler_zyx(q)
    yaw, pitch, roll = rot(q).as_euler("ZYX")
    if abs(math.cos(pitch)) < 1e-2:  # near gimbal lock: roll/yaw split is arbitrary
        return
    np.testing.assert_allclose(wrap(np.array([r, p, y]) - [roll, pitch, yaw]), 0.0, atol=1e-8)
    assert -math.pi / 2 <= p <= math.pi / 2


def test_euler_batch_shapes() -> None:
    r = np.array([0.1, -0.2, 0.3])
    q = quat.from_euler_zyx(r, 2 * r, -r)
    assert q.shape == (3, 4)
    np.testing.assert_allclose(quat.to_euler_zyx(q), np.stack([r, 2 * r, -r], axis=-1),
                               atol=1e-12)
    assert quat.to_euler_zyx(q).shape == (3, 3)


# --- geodesic angle, normalized -----------------------------------------------------------


@SETTINGS
@given(unit_quaternions(), unit_quaternions())
def test_geodesic_angle_matches_scipy(q1: tuple, q2: tuple) -> None:
    angle = quat.geodesic_angle_rad(quat.error(q2, q1))
    expected = (rot(q1).inv() * rot(q2)).magnitude()
    assert isinstance(angle, float)
    # acos near 1 loses precision: at most ~2 sqrt(2 eps) ~ 4e-8 rad
    assert angle == pytest.approx(expected, abs=1e-7)
    assert 0.0 <= angle <= math.pi


def test_geodesic_angle_values_and_batch() -> None:
    qs = np.array([quat.from_euler_zyx(0.0, 0.0, a) for a in (0.0, 0.5, math.pi, 1.5 * math.pi)])
    out = quat.geodesic_angle_rad(qs)
    assert isinstance(out, np.ndarray) and out.shape == (4,)
    np.testing.assert_allclose(out, [0.0, 0.5, math.pi, 0.5 * math.pi], atol=1e-7)
    # q and -q are the same rotation
    assert quat.geodesic_angle_rad(-qs[1]) == pytest.approx(0.5, abs=1e-12)


@SETTINGS
@given(st.tuples(*[st.floats(-1e6, 1e6, allow_nan=False)] * 4))
def test_normalized_gives_unit_quaternion(q: tuple) -> None:
    n = math.sqrt(sum(c * c for c in q))
    out = quat.normalized(q)
    if n < 1e-6:
        assert out is None
        return
    assert out is not None and len(out) == 4
    assert quat.norm(out) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(out, np.array(q) / n, rtol=1e-14, atol=1e-300)


@pytest.mark.parametrize(
    "bad",
    [
        (0.0, 0.0, 0.0, 0.0),
        (1e-9, 0.0, 0.0, 0.0),
        (math.nan, 0.0, 0.0, 0.0),
        (1.0, math.nan, 0.0, 0.0),
        (math.inf, 0.0, 0.0, 0.0),
        (1.0, 0.0, -math.inf, 0.0),
        (1.0, 0.0, 0.0),
        (1.0, 0.0, 0.0, 0.0, 0.0),
        (),
    ],
)
def test_normalized_rejects(bad: tuple) -> None:
    assert quat.normalized(bad) is None


# --- batch wrappers -----------------------------------------------------------------------

batch_quats = st.lists(unit_quaternions(), min_size=1, max_size=12)


@SETTINGS
@given(batch_quats, st.data())
def test_multiply_batch_equals_scalar(ps: list, data: st.DataObject) -> None:
    qs = data.draw(st.lists(unit_quaternions(), min_size=len(ps), max_size=len(ps)))
    out = quat.multiply_batch(np.array(ps), np.array(qs))
    assert out.shape == (len(ps), 4)
    for row, p, q in zip(out, ps, qs, strict=True):
        np.testing.assert_array_equal(row, quat.multiply(p, q))


@SETTINGS
@given(batch_quats, unit_quaternions(), st.data())
def test_error_batch_equals_scalar(qs: list, q_d: tuple, data: st.DataObject) -> None:
    q_arr = np.array(qs)
    out = quat.error_batch(q_arr, np.array(q_d))  # (4,) reference
    assert out.shape == (len(qs), 4)
    for row, q in zip(out, qs, strict=True):
        np.testing.assert_array_equal(row, quat.error(q, q_d))
    refs = data.draw(st.lists(unit_quaternions(), min_size=len(qs), max_size=len(qs)))
    out_n = quat.error_batch(q_arr, np.array(refs))  # (N, 4) references
    for row, q, r in zip(out_n, qs, refs, strict=True):
        np.testing.assert_array_equal(row, quat.error(q, r))


@SETTINGS
@given(batch_quats, st.data())
def test_scalar_functions_accept_component_arrays(qs: list, data: st.DataObject) -> None:
    # The arithmetic works on arrays of N components (the batch path of the law).
    ws = data.draw(st.lists(rates, min_size=len(qs), max_size=len(qs)))
    q_arr, w_arr = np.array(qs), np.array(ws)
    kin = np.stack(quat.kinematics(q_arr.T, w_arr.T), axis=-1)
    vb = np.stack(quat.ned_to_body(q_arr.T, w_arr.T), axis=-1)
    for i, (q, w) in enumerate(zip(qs, ws, strict=True)):
        np.testing.assert_array_equal(kin[i], quat.kinematics(q, w))
        np.testing.assert_array_equal(vb[i], quat.ned_to_body(q, w))
