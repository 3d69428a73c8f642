"""The bounded law of Theorem 1 (eqs. (11), (26), (28)), its gains and its Lyapunov function.

Gamma_i = -sat_{gamma_max_i}(kappa omega_i / rho_i + sign(qe0) kappa qe_i), with
0 < kappa <= min(gamma_max)/2 and rho_i > 0; (31) is the same without the saturation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from strategies import unit_quaternions

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from autopilot.law import (
    BoundedLaw,
    GainError,
    Gains,
    UnboundedLaw,
    lyapunov_w,
    make_law,
)
from sitl.integrator import renormalise_quaternion, rk4_step
from sitl.rigid_body import RigidBody
from sitl.scenarios import SCENARIOS
from sitl.simulation import Model, simulate

PAPER = Gains.paper()
J_PAPER = np.diag([8.28e-3, 8.28e-3, 15.7e-3])
# A full (non-diagonal) symmetric positive-definite inertia (eigenvalues 6.6e-3 .. 16.3e-3).
J_FULL = np.array([[8.28e-3, 1.5e-3, -1.0e-3], [1.5e-3, 9.0e-3, 2.0e-3],
                   [-1.0e-3, 2.0e-3, 15.7e-3]])





# Any quaternion, not necessarily unit, of bounded magnitude.
any_quats = st.tuples(*[st.floats(-10.0, 10.0, allow_nan=False)] * 4)
# Rates from tiny to huge (1e6 rad/s).
any_rates = st.tuples(*[st.floats(-1e6, 1e6, allow_nan=False)] * 3)


@st.composite
def valid_gains(draw: st.DrawFn) -> Gains:
    gmax = tuple(draw(st.floats(1e-3, 10.0)) for _ in range(3))
    kappa = draw(st.floats(1e-4, 1.0)) * min(gmax) / 2.0
    rho = tuple(draw(st.floats(1e-2, 100.0)) for _ in range(3))
    return Gains(kappa=kappa, rho_rad_s=rho, gamma_max_nm=gmax)


# --- Gains --------------------------------------------------------------------------------


def test_paper_gains() -> None:
    g = Gains.paper()
    assert g.kappa == 0.075
    assert g.rho_rad_s == (4.2, 4.2, 1.74)
    assert g.gamma_max_nm == (0.40, 0.40, 0.15)
    assert g.kappa <= min(g.gamma_max_nm) / 2.0  # the equality case of Theorem 1


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        # kappa <= min(gamma_max)/2
        (dict(kappa=0.0751, rho_rad_s=(4.2, 4.2, 1.74), gamma_max_nm=(0.4, 0.4, 0.15)),
         ("Theorem 1", "kappa", "min(gamma_max)/2")),
        (dict(kappa=0.5, rho_rad_s=(1, 1, 1), gamma_max_nm=(0.4, 0.4, 0.15)),
         ("Theorem 1", "kappa", "min(gamma_max)/2")),
        # kappa > 0
        (dict(kappa=0.0, rho_rad_s=(1, 1, 1), gamma_max_nm=(0.4, 0.4, 0.15)),
         ("Theorem 1", "kappa")),
        (dict(kappa=-0.01, rho_rad_s=(1, 1, 1), gamma_max_nm=(0.4, 0.4, 0.15)),
         ("Theorem 1", "kappa")),
        # rho > 0
        (dict(kappa=0.05, rho_rad_s=(1, 0.0, 1), gamma_max_nm=(0.4, 0.4, 0.15)),
         ("Theorem 1", "rho")),
        (dict(kappa=0.05, rho_rad_s=(1, 1, -2.0), gamma_max_nm=(0.4, 0.4, 0.15)),
         ("Theorem 1", "rho")),
        # gamma_max > 0
        (dict(kappa=0.05, rho_rad_s=(1, 1, 1), gamma_max_nm=(0.4, -0.4, 0.15)),
         ("Theorem 1", "gamma_max")),
        (dict(kappa=0.05, rho_rad_s=(1, 1, 1), gamma_max_nm=(0.0, 0.4, 0.15)),
         ("Theorem 1", "gamma_max")),
    ],
)
def test_gains_theorem1_rules(kwargs: dict, words: tuple[str, ...]) -> None:
    with pytest.raises(GainError) as info:
        Gains(**kwargs)
    for w in words:
        assert w in str(info.value)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(kappa=math.nan, rho_rad_s=(1, 1, 1), gamma_max_nm=(0.4, 0.4, 0.15)),
        dict(kappa=0.05, rho_rad_s=(1, math.inf, 1), gamma_max_nm=(0.4, 0.4, 0.15)),
        dict(kappa=0.05, rho_rad_s=(1, 1, 1), gamma_max_nm=(0.4, 0.4, math.nan)),
        dict(kappa=math.inf, rho_rad_s=(1, 1, 1), gamma_max_nm=(0.4, 0.4, math.inf)),
    ],
)
def test_gains_non_finite(kwargs: dict) -> None:
    with pytest.raises(GainError, match="finite"):
        Gains(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(kappa=0.05, rho_rad_s=(1, 1), gamma_max_nm=(0.4, 0.4, 0.15)),
        dict(kappa=0.05, rho_rad_s=(1, 1, 1, 1), gamma_max_nm=(0.4, 0.4, 0.15)),
        dict(kappa=0.05, rho_rad_s=(1, 1, 1), gamma_max_nm=(0.4,)),
        dict(kappa=0.05, rho_rad_s=(), gamma_max_nm=()),
    ],
)
def test_gains_wrong_length(kwargs: dict) -> None:
    with pytest.raises(GainError, match="3"):
        Gains(**kwargs)


def test_gain_error_is_value_error() -> None:
    assert issubclass(GainError, ValueError)


def test_gains_are_normalised_to_float_tuples() -> None:
    g = Gains(kappa=np.float64(0.05), rho_rad_s=np.array([1, 2, 3]), gamma_max_nm=[0.4, 0.4, 0.2])
    assert g.rho_rad_s == (1.0, 2.0, 3.0) and isinstance(g.rho_rad_s, tuple)
    assert g.gamma_max_nm == (0.4, 0.4, 0.2) and type(g.kappa) is float


def test_from_slew_limits_corollary1() -> None:
    g = Gains.from_slew_limits((-4.2, 4.2, -1.74), (0.40, 0.40, 0.15))
    assert g.rho_rad_s == (4.2, 4.2, 1.74)  # rho_i = |omega_i max|
    assert g.kappa == pytest.approx(0.075)  # min(gamma_max)/2 by default
    assert g.kappa == min(g.gamma_max_nm) / 2.0
    g2 = Gains.from_slew_limits((1.0, 2.0, 3.0), (0.4, 0.3, 0.5), kappa=0.01)
    assert g2.kappa == 0.01 and g2.rho_rad_s == (1.0, 2.0, 3.0)
    with pytest.raises(GainError, match="Theorem 1"):
        Gains.from_slew_limits((1.0, 2.0, 3.0), (0.4, 0.3, 0.5), kappa=0.2)
    with pytest.raises(GainError, match="rho"):
        Gains.from_slew_limits((0.0, 2.0, 3.0), (0.4, 0.3, 0.5))


def test_make_law() -> None:
    assert isinstance(make_law("bounded", PAPER), BoundedLaw)
    assert isinstance(make_law("unbounded", PAPER), UnboundedLaw)
    assert make_law("bounded", PAPER, sign_selection=False).sign_selection is False
    with pytest.raises(ValueError, match="unknown law"):
        make_law("pid", PAPER)


# --- boundedness --------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(valid_gains(), any_quats, any_rates, st.one_of(st.none(), unit_quaternions()),
       st.booleans())
def test_bounded_law_never_exceeds_bounds(gains: Gains, q: tuple, w: tuple, q_d: tuple | None,
                                          sign: bool) -> None:
    law = BoundedLaw(gains, sign_selection=sign)
    out = law.torque(q, w) if q_d is None else law.torque(q, w, q_d)
    assert out.fault is False
    for g, gmax in zip(out.gamma_nm, gains.gamma_max_nm, strict=True):
        assert math.isfinite(g) and abs(g) <= gmax
    batch = law.torque_batch(np.array([q]), np.array([w])) if q_d is None else \
        law.torque_batch(np.array([q]), np.array([w]), np.array(q_d))
    assert np.all(np.abs(batch.gamma_nm) <= np.array(gains.gamma_max_nm))
    assert not batch.fault.any()


@settings(max_examples=100, deadline=None)
@given(valid_gains(), st.integers(1, 40), st.integers(0, 2**32 - 1))
def test_bounded_law_batch_bound_large_batches(gains: Gains, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-10, 10, (n, 4))
    w = rng.uniform(-1e6, 1e6, (n, 3)) * rng.choice([1e-6, 1e-3, 1.0], (n, 1))
    out = BoundedLaw(gains).torque_batch(q, w, rng.normal(size=(n, 4)))
    assert out.gamma_nm.shape == (n, 3)
    assert np.all(np.abs(out.gamma_nm) <= np.array(gains.gamma_max_nm))


def test_huge_rates_saturate_with_opposite_sign() -> None:
    law = BoundedLaw(PAPER)
    out = law.torque((1.0, 0.0, 0.0, 0.0), (1e6, -1e6, 1e6))
    assert out.gamma_nm == (-0.40, 0.40, -0.15)
    assert out.demand_nm[0] == pytest.approx(-0.075 / 4.2 * 1e6)


@settings(max_examples=300, deadline=None)
@given(valid_gains(), any_quats, st.tuples(*[st.floats(-50.0, 50.0)] * 3),
       st.one_of(st.none(), unit_quaternions()), st.booleans())
def test_linear_region_equals_unbounded(gains: Gains, q: tuple, w: tuple, q_d: tuple | None,
                                        sign: bool) -> None:
    args = (q, w) if q_d is None else (q, w, q_d)
    b = BoundedLaw(gains, sign_selection=sign).torque(*args)
    u = UnboundedLaw(gains, sign_selection=sign).torque(*args)
    assert b.demand_nm == u.gamma_nm == u.demand_nm
    for gi, ui, gmax in zip(b.gamma_nm, u.gamma_nm, gains.gamma_max_nm, strict=True):
        if abs(ui) <= gmax:
            assert gi == ui  # exactly (31) in the linear region
        else:
            assert gi == math.copysign(gmax, ui)  # sat_M of Definition 1


def test_unbounded_is_eq31() -> None:
    q = quat.normalized((0.9, 0.2, -0.3, 0.1))
    assert q is not None
    w = (30.0, -70.0, 25.0)
    out = UnboundedLaw(PAPER).torque(q, w)
    k, rho = PAPER.kappa, PAPER.rho_rad_s
    expected = [-k / rho[i] * w[i] - k * q[i + 1] for i in range(3)]
    np.testing.assert_allclose(out.gamma_nm, expected, rtol=1e-14)
    assert abs(out.gamma_nm[1]) > PAPER.gamma_max_nm[1]  # not bounded


def test_linear_region_small_state_paper_values() -> None:
    # Small error and rates: both laws give (21), -kappa/rho (omega + rho q).
    q = quat.from_euler_zyx(0.05, -0.03, 0.02)
    w = (0.1, -0.2, 0.05)
    b = BoundedLaw(PAPER).torque(tuple(q), w)
    expected = [-PAPER.kappa / r * (wi + r * qi)
                for r, wi, qi in zip(PAPER.rho_rad_s, w, q[1:], strict=True)]
    np.testing.assert_allclose(b.gamma_nm, expected, rtol=1e-13)


# --- sign selection -----------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(valid_gains(), unit_quaternions(), st.tuples(*[st.floats(-20.0, 20.0)] * 3),
       st.one_of(st.none(), unit_quaternions()))
def test_sign_selection_is_invariant_under_q_to_minus_q(gains: Gains, q: tuple, w: tuple,
                                                        q_d: tuple | None) -> None:
    law = BoundedLaw(gains)
    neg = tuple(-c for c in q)
    extra = () if q_d is None else (q_d,)
    qe = q if q_d is None else quat.error(q, q_d)
    # at qe0 = 0 (180 deg) both rotations are equally short and sign(0) = +1 decides
    assume(qe[0] != 0.0)
    assert law.torque(q, w, *extra) == law.torque(neg, w, *extra)
    if q_d is not None:
        assert law.torque(q, w, q_d) == law.torque(q, w, tuple(-c for c in q_d))
    # With qe0 < 0 the torque is that of the error -qe (the shorter rotation).
    if qe[0] < 0.0:
        positive = tuple(-c for c in qe)
        assert law.torque(qe, w).gamma_nm == law.torque(positive, w).gamma_nm


def test_without_sign_selection_q_and_minus_q_differ() -> None:
    law11 = BoundedLaw(PAPER, sign_selection=False)
    law26 = BoundedLaw(PAPER)
    q = quat.normalized((-0.9, 0.1, 0.2, 0.3))
    assert q is not None
    neg = tuple(-c for c in q)
    w = (0.0, 0.0, 0.0)
    assert law11.torque(q, w).gamma_nm != law11.torque(neg, w).gamma_nm
    assert law26.torque(q, w).gamma_nm == law26.torque(neg, w).gamma_nm
    assert law26.torque(q, w).gamma_nm == law11.torque(neg, w).gamma_nm


def test_sign_selection_takes_shorter_rotation() -> None:
    # Yaw 200 deg (q0 = cos 100 deg < 0): the short way back is +160 deg (positive yaw torque);
    # eq. (11) without selection turns the long way (-200 deg).
    q = tuple(float(c) for c in quat.from_euler_zyx(0.0, 0.0, math.radians(200.0)))
    assert q[0] < 0.0
    w = (0.0, 0.0, 0.0)
    assert BoundedLaw(PAPER).torque(q, w).gamma_nm[2] > 0.0
    assert BoundedLaw(PAPER, sign_selection=False).torque(q, w).gamma_nm[2] < 0.0
    # Same with a reference (28): at yaw 10 deg asked for yaw 220 deg -> go negative.
    q_d = tuple(float(c) for c in quat.from_euler_zyx(0.0, 0.0, math.radians(220.0)))
    q_now = tuple(float(c) for c in quat.from_euler_zyx(0.0, 0.0, math.radians(10.0)))
    assert BoundedLaw(PAPER).torque(q_now, w, q_d).gamma_nm[2] < 0.0


def test_sign_of_zero_scalar_part_is_positive() -> None:
    q = (0.0, 0.0, 0.0, 1.0)  # 180 deg about z: sign(0) = +1 (matches W of (27))
    a = BoundedLaw(PAPER).torque(q, (0.0, 0.0, 0.0))
    b = BoundedLaw(PAPER, sign_selection=False).torque(q, (0.0, 0.0, 0.0))
    assert a == b
    out = BoundedLaw(PAPER).torque_batch(np.array([q]), np.zeros((1, 3)))
    np.testing.assert_array_equal(out.gamma_nm[0], a.gamma_nm)


# --- non-finite input ---------------------------------------------------------------------

BAD = [math.nan, math.inf, -math.inf]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("law_cls", [BoundedLaw, UnboundedLaw])
@pytest.mark.parametrize("bad", BAD)
@pytest.mark.parametrize(("where", "index"),
                         [("q", 0), ("q", 2), ("w", 0), ("w", 2), ("qd", 0), ("qd", 3)])
def test_non_finite_input_gives_zero_torque_and_fault(law_cls: type, bad: float,
                                                      where: str, index: int) -> None:
    law = law_cls(PAPER)
    q = [0.9, 0.1, -0.2, 0.3]
    w = [0.5, -0.4, 0.3]
    q_d = [1.0, 0.0, 0.0, 0.0]
    {"q": q, "w": w, "qd": q_d}[where][index] = bad
    out = law.torque(q, w, q_d)
    assert out.fault is True
    assert out.gamma_nm == (0.0, 0.0, 0.0)
    assert all(math.isnan(d) for d in out.demand_nm)
    batch = law.torque_batch(np.array([q]), np.array([w]), np.array(q_d))
    assert batch.fault.tolist() == [True]
    np.testing.assert_array_equal(batch.gamma_nm, np.zeros((1, 3)))
    assert np.isnan(batch.demand_nm).all()
    if where != "qd":  # also without a reference argument
        out2 = law.torque(q, w)
        assert out2.fault is True and out2.gamma_nm == (0.0, 0.0, 0.0)
        b2 = law.torque_batch(np.array([q]), np.array([w]))
        assert b2.fault.tolist() == [True] and not b2.gamma_nm.any()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("law_cls", [BoundedLaw, UnboundedLaw])
def test_batch_zeroes_only_bad_rows(law_cls: type) -> None:
    rng = np.random.default_rng(3)
    n = 8
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w = rng.normal(size=(n, 3))
    q_d = rng.normal(size=(n, 4))
    q_d /= np.linalg.norm(q_d, axis=1, keepdims=True)
    q[1, 2] = math.nan
    w[4, 0] = math.inf
    q_d[6, 3] = -math.inf
    law = law_cls(PAPER)
    out = law.torque_batch(q, w, q_d)
    bad = np.zeros(n, dtype=bool)
    bad[[1, 4, 6]] = True
    np.testing.assert_array_equal(out.fault, bad)
    np.testing.assert_array_equal(out.gamma_nm[bad], 0.0)
    assert np.isnan(out.demand_nm[bad]).all()
    assert np.isfinite(out.demand_nm[~bad]).all()
    for i in np.flatnonzero(~bad):
        scalar = law.torque(tuple(q[i]), tuple(w[i]), tuple(q_d[i]))
        np.testing.assert_allclose(out.gamma_nm[i], scalar.gamma_nm, rtol=0, atol=1e-12)
        assert np.any(out.gamma_nm[i] != 0.0)


# --- scalar and batch forms agree ---------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(valid_gains(), st.integers(1, 30), st.integers(0, 2**32 - 1),
       st.sampled_from(["none", "single", "rows"]), st.booleans(), st.booleans())
def test_scalar_and_batch_agree(gains: Gains, n: int, seed: int, ref: str, sign: bool,
                                bounded: bool) -> None:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4)) * rng.choice([0.1, 1.0, 3.0], (n, 1))  # not always unit
    w = rng.normal(size=(n, 3)) * rng.choice([0.01, 1.0, 100.0, 1e5], (n, 1))
    law = (BoundedLaw if bounded else UnboundedLaw)(gains, sign_selection=sign)
    if ref == "none":
        out = law.torque_batch(q, w)
        refs = [None] * n
    elif ref == "single":
        q_d = rng.normal(size=4)
        q_d /= np.linalg.norm(q_d)
        out = law.torque_batch(q, w, q_d)
        refs = [tuple(q_d)] * n
    else:
        q_d = rng.normal(size=(n, 4))
        q_d /= np.linalg.norm(q_d, axis=1, keepdims=True)
        out = law.torque_batch(q, w, q_d)
        refs = [tuple(r) for r in q_d]
    assert out.gamma_nm.shape == (n, 3) and out.demand_nm.shape == (n, 3)
    assert out.fault.shape == (n,) and not out.fault.any()
    for i in range(n):
        args = (tuple(q[i]), tuple(w[i])) + (() if refs[i] is None else (refs[i],))
        s = law.torque(*args)
        np.testing.assert_allclose(out.gamma_nm[i], s.gamma_nm, rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.demand_nm[i], s.demand_nm, rtol=1e-12, atol=1e-12)
        assert bool(out.fault[i]) is s.fault


def test_batch_accepts_single_rows() -> None:
    law = BoundedLaw(PAPER)
    q = (0.9, 0.1, -0.2, 0.3)
    w = (0.5, -0.4, 0.3)
    out = law.torque_batch(q, w)
    assert out.gamma_nm.shape == (1, 3)
    np.testing.assert_allclose(out.gamma_nm[0], law.torque(q, w).gamma_nm, atol=1e-15)


# --- Lyapunov function (16)/(27) ----------------------------------------------------------


def test_lyapunov_w_formula() -> None:
    q = quat.normalized((0.8, 0.1, -0.5, 0.2))
    assert q is not None
    w = np.array([0.3, -0.2, 1.1])
    k = 0.075
    kin = 0.5 * w @ J_PAPER @ w
    assert lyapunov_w(q, w, J_PAPER, k) == pytest.approx(kin + 2 * k * (1 - q[0]), rel=1e-14)
    neg = tuple(-c for c in q)
    # (27): 2 kappa (1 + q0) for q0 < 0; (16): 2 kappa (1 - q0)
    assert lyapunov_w(neg, w, J_PAPER, k) == pytest.approx(kin + 2 * k * (1 + neg[0]), rel=1e-14)
    assert lyapunov_w(neg, w, J_PAPER, k, sign_selection=False) == pytest.approx(
        kin + 2 * k * (1 - neg[0]), rel=1e-14)
    batch = lyapunov_w(np.array([q, neg]), np.array([w, w]), J_PAPER, k)
    np.testing.assert_allclose(batch, [lyapunov_w(q, w, J_PAPER, k)] * 2, rtol=1e-14)
    assert lyapunov_w(quat.IDENTITY, (0, 0, 0), J_PAPER, k) == 0.0


@settings(max_examples=400, deadline=None)
@given(valid_gains(), unit_quaternions(), st.tuples(*[st.floats(-100.0, 100.0)] * 3),
       st.sampled_from([J_PAPER, J_FULL]), st.booleans())
def test_lyapunov_derivative_non_positive_everywhere(gains: Gains, q: tuple, w: tuple,
                                                     j: np.ndarray, sign: bool) -> None:
    # dW/dt = grad W . f(y) along (5)-(6) with the law's torque, computed from RigidBody's
    # right-hand side: <= 0 at every state, inside or outside |omega_i| <= rho_i (Theorem 1).
    assume(not sign or q[0] != 0.0)  # W of (27) is not differentiable at q0 = 0
    law = BoundedLaw(gains, sign_selection=sign)
    body = RigidBody(j)
    f = body.derivative([*q, *w], law.torque(q, w).gamma_nm)
    s = (1.0 if q[0] >= 0.0 else -1.0) if sign else 1.0
    wv = np.array(w)
    kinetic_rate = wv @ j @ np.array(f[4:7])
    dw = kinetic_rate - 2.0 * gains.kappa * s * f[0]
    scale = float(np.linalg.norm(wv)) ** 3 * float(np.abs(j).max()) + gains.kappa
    assert dw <= 1e-13 * scale + 1e-15


H_LOOP = 1e-3  # s, RK4 step of the continuous closed loop


def closed_loop(law: BoundedLaw, j: np.ndarray, q0: tuple, w0: tuple,
                seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """W, q0 and |omega| along the continuous closed loop, law inside the RK4 derivative."""
    body = RigidBody(j)

    def f(y: list) -> list:
        return body.derivative(y, law.torque(y[0:4], y[4:7]).gamma_nm)

    def w_of(y: list) -> float:
        return lyapunov_w(y[0:4], y[4:7], j, law.gains.kappa, sign_selection=law.sign_selection)

    y = [*q0, *w0]
    values, scalar, speed = [w_of(y)], [y[0]], [math.dist(y[4:7], (0, 0, 0))]
    for _ in range(round(seconds / H_LOOP)):
        y = renormalise_quaternion(rk4_step(f, y, H_LOOP), 0)
        values.append(w_of(y))
        scalar.append(y[0])
        speed.append(math.dist(y[4:7], (0, 0, 0)))
    return np.array(values), np.array(scalar), np.array(speed)


def assert_w_non_increasing(law: BoundedLaw, values: np.ndarray, scalar: np.ndarray,
                            speed: np.ndarray) -> None:
    """W[k+1] <= W[k] + 1e-9, except across a switch of sign(q0) for (26).

    With sign selection the law jumps by 2 kappa q_i when q0 crosses 0 (a 180 deg error),
    so over the one RK4 step that straddles the switch the integration error is O(h), not
    O(h^5): at most 2 kappa |omega| h (the torque jump acting for at most one step).
    Measured up to 1.1e-5 in such steps (yaw 175 deg, omega3 = 1.41 rad/s); elsewhere W
    never rose (largest step change -1.9e-7 over 150 random runs).
    """
    rise = np.diff(values)
    if law.sign_selection:
        sign = np.where(scalar >= 0.0, 1.0, -1.0)
        switch = sign[1:] != sign[:-1]
    else:
        switch = np.zeros(rise.size, dtype=bool)  # (11) is continuous: no exception
    assert rise[~switch].max(initial=-math.inf) <= 1e-9
    if switch.any():
        bound = 2.0 * law.gains.kappa * np.maximum(speed[1:], speed[:-1]) * H_LOOP
        assert np.all(rise[switch] <= bound[switch])


@settings(max_examples=8, deadline=None)
@given(unit_quaternions(), st.tuples(*[st.floats(-3.0, 3.0)] * 3),
       st.sampled_from([J_PAPER, J_FULL]), st.booleans())
def test_w_non_increasing_along_continuous_closed_loop(q: tuple, w_over_rho: tuple,
                                                       j: np.ndarray, sign: bool) -> None:
    # Initial rates up to 3 rho_i (beyond the rho set); RK4 at h = 1e-3 s, renormalised.
    law = BoundedLaw(PAPER, sign_selection=sign)
    w = tuple(x * r for x, r in zip(w_over_rho, PAPER.rho_rad_s, strict=True))
    values, scalar, speed = closed_loop(law, j, q, w, seconds=1.5)
    assert_w_non_increasing(law, values, scalar, speed)
    assert values[-1] <= values[0]


@pytest.mark.parametrize("j", [J_PAPER, J_FULL], ids=["diagonal", "full"])
@pytest.mark.parametrize("sign", [True, False], ids=["eq26", "eq11"])
@pytest.mark.parametrize(
    ("euler_deg", "rates"),
    [((-28.0, 13.0, -23.0), (0.0, 0.0, 0.0)),  # section 5.1
     ((170.0, -60.0, 120.0), (20.0, -15.0, 8.0)),  # tumbling, far beyond rho
     ((0.0, 0.0, 175.0), (0.0, 0.0, 1.4077)),  # crosses q0 = 0 (180 deg) once
     ((0.0, 0.0, 179.0), (0.0, 0.0, -5.0))],
)
def test_w_decreases_from_fixed_states(j: np.ndarray, sign: bool, euler_deg: tuple,
                                       rates: tuple) -> None:
    law = BoundedLaw(PAPER, sign_selection=sign)
    q = tuple(float(c) for c in quat.from_euler_zyx(*np.radians(euler_deg)))
    values, scalar, speed = closed_loop(law, j, q, rates, seconds=3.0)
    assert_w_non_increasing(law, values, scalar, speed)
    assert values[-1] < 0.05 * values[0]


def test_w_decreases_in_sampled_data_76hz_loop() -> None:
    vehicle = load_vehicle()
    law = BoundedLaw(PAPER)
    traj = simulate(SCENARIOS["paper-stabilization"], law, vehicle, model=Model.RIGID_BODY,
                    noise=False)
    w = lyapunov_w(traj.q, traj.omega_rad_s, vehicle.inertia_kg_m2, PAPER.kappa)
    assert w[-1] < 0.01 * w[0]
    assert w.max() <= w[0] + 1e-9
