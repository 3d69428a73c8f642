"""AHRS model (3DM-G of section 5): noise, bias, gyro saturation (Corollary 2), latency."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from strategies import unit_quaternions

from airframe.vehicle import AhrsParams, load_vehicle
from autopilot import quaternion as quat
from sitl.ahrs import Ahrs

PARAMS = load_vehicle().ahrs
CLEAN = PARAMS.without_noise()

in_range_rates = st.tuples(*[st.floats(-5.0, 5.0)] * 3)  # within +-300 deg/s = 5.24 rad/s




def f32(x: float) -> float:
    return float(np.float32(x))


def ahrs(params: AhrsParams = PARAMS, seed: int = 0) -> Ahrs:
    return Ahrs(params, np.random.default_rng(seed))


def test_paper_ahrs_parameters() -> None:
    assert PARAMS.rate_hz == 76.0
    assert PARAMS.rate_range_deg_s == (300.0, 300.0, 300.0)
    assert PARAMS.float32 is True
    assert CLEAN.attitude_noise_deg == 0.0 and CLEAN.rate_noise_deg_s == 0.0
    assert CLEAN.rate_bias_deg_s == (0.0, 0.0, 0.0)
    assert CLEAN.rate_range_deg_s == PARAMS.rate_range_deg_s


@settings(max_examples=200, deadline=None)
@given(unit_quaternions(), in_range_rates)
def test_no_noise_sample_is_float32_truth(q: tuple, w: tuple) -> None:
    s = ahrs(CLEAN).sample(q, w)
    assert s.q == tuple(f32(c) for c in q)
    assert s.omega_rad_s == tuple(f32(c) for c in w)
    assert all(isinstance(c, float) for c in (*s.q, *s.omega_rad_s))


def test_float32_false_gives_float64() -> None:
    params = dataclasses.replace(CLEAN, float32=False)
    q = tuple(float(c) for c in quat.from_euler_zyx(0.1234567891, -0.3, 2.2))
    w = (0.1234567891234, -1.0000000001, 3.3333333333333)
    s = ahrs(params).sample(q, w)
    assert s.omega_rad_s == w
    np.testing.assert_allclose(s.q, q, rtol=0, atol=1e-15)  # renormalised
    assert s.omega_rad_s[0] != f32(w[0])  # not single precision
    assert any(c != f32(c) for c in s.q)


def test_non_unit_quaternion_is_normalised() -> None:
    s = ahrs(dataclasses.replace(CLEAN, float32=False)).sample((2.0, 0.0, 0.0, 0.0), (0, 0, 0))
    assert s.q == (1.0, 0.0, 0.0, 0.0)


def sequence(seed: int, n: int = 50, params: AhrsParams = PARAMS) -> list:
    a = ahrs(params, seed)
    q = tuple(float(c) for c in quat.from_euler_zyx(0.2, -0.1, 0.5))
    return [a.sample(q, (0.1 * k, -0.2, 0.3)) for k in range(n)]


def test_same_seed_same_samples() -> None:
    assert sequence(7) == sequence(7)


def test_different_seed_different_samples() -> None:
    a, b = sequence(7), sequence(8)
    assert all(x.q != y.q and x.omega_rad_s != y.omega_rad_s for x, y in zip(a, b, strict=True))


def test_noise_statistics() -> None:
    n = 5000
    a = ahrs(dataclasses.replace(PARAMS, float32=False), seed=42)
    q = tuple(float(c) for c in quat.from_euler_zyx(0.3, 0.2, -1.0))
    w = np.array([0.5, -1.0, 2.0])
    samples = [a.sample(q, tuple(w)) for _ in range(n)]
    rate_err = np.array([s.omega_rad_s for s in samples]) - w
    sigma_rate = math.radians(PARAMS.rate_noise_deg_s)
    np.testing.assert_allclose(rate_err.std(axis=0), sigma_rate, rtol=0.10)
    assert np.abs(rate_err.mean(axis=0)).max() < 4.0 * sigma_rate / math.sqrt(n)
    # attitude: q_m = q (x) exp(delta/2), delta ~ N(0, sigma^2 I3) in body axes
    truth = Rotation.from_quat(q, scalar_first=True)
    meas = Rotation.from_quat(np.array([s.q for s in samples]), scalar_first=True)
    delta = (truth.inv() * meas).as_rotvec()
    sigma_att = math.radians(PARAMS.attitude_noise_deg)
    np.testing.assert_allclose(delta.std(axis=0), sigma_att, rtol=0.10)
    rms_angle = math.sqrt(np.mean(np.sum(delta**2, axis=1)))
    assert rms_angle == pytest.approx(math.sqrt(3.0) * sigma_att, rel=0.10)
    for s in samples:
        assert quat.norm(s.q) == pytest.approx(1.0, abs=1e-15)


def test_noise_on_rates_only() -> None:
    params = dataclasses.replace(CLEAN, rate_noise_deg_s=1.0)
    q = tuple(float(c) for c in quat.from_euler_zyx(0.3, 0.2, -1.0))
    out = [ahrs(params, 3).sample(q, (0.0, 0.0, 0.0)) for _ in range(3)]
    assert all(s.q == tuple(f32(c) for c in q) for s in out)
    assert all(s.omega_rad_s != (0.0, 0.0, 0.0) for s in out)


def test_rate_saturation_corollary2() -> None:
    params = dataclasses.replace(CLEAN, rate_range_deg_s=(250.0, 100.0, 300.0), float32=False)
    a = ahrs(params)
    s = a.sample(quat.IDENTITY, (10.0, -10.0, 1.0))
    assert s.omega_rad_s == (math.radians(250.0), -math.radians(100.0), 1.0)
    s = a.sample(quat.IDENTITY, (-1e6, 1e6, -math.radians(299.0)))
    assert s.omega_rad_s == (-math.radians(250.0), math.radians(100.0), -math.radians(299.0))


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(-100.0, 100.0)] * 3), st.integers(0, 2**16))
def test_saturated_rates_never_exceed_range_with_noise(w: tuple, seed: int) -> None:
    a = ahrs(PARAMS, seed)
    top = f32(math.radians(300.0))
    for _ in range(5):
        s = a.sample(quat.IDENTITY, w)
        assert all(abs(x) <= top for x in s.omega_rad_s)


def test_bias_is_added() -> None:
    params = dataclasses.replace(CLEAN, rate_bias_deg_s=(1.0, -2.0, 3.0), float32=False)
    w = (0.1, 0.2, -0.3)
    s = ahrs(params).sample(quat.IDENTITY, w)
    expected = tuple(wi + math.radians(b) for wi, b in zip(w, (1.0, -2.0, 3.0), strict=True))
    assert s.omega_rad_s == pytest.approx(expected, abs=1e-15)
    # the bias is applied before the saturation
    top = math.radians(300.0)
    s = ahrs(params).sample(quat.IDENTITY, (top, -top, top - math.radians(1.0)))
    assert s.omega_rad_s == pytest.approx((top, -top, top), abs=1e-15)


def test_without_noise_removes_bias() -> None:
    params = dataclasses.replace(PARAMS, rate_bias_deg_s=(1.0, 1.0, 1.0)).without_noise()
    assert params.rate_bias_deg_s == (0.0, 0.0, 0.0)
    s = ahrs(params).sample(quat.IDENTITY, (0.25, 0.5, -0.5))
    assert s.omega_rad_s == (0.25, 0.5, -0.5)


@pytest.mark.parametrize("latency", [0, 1, 3])
def test_latency_delays_by_exactly_l_samples(latency: int) -> None:
    params = dataclasses.replace(CLEAN, latency_samples=latency, float32=False)
    a = ahrs(params)
    inputs = [(0.01 * k, -0.02 * k, 0.5) for k in range(20)]
    out = [a.sample(quat.IDENTITY, w).omega_rad_s for w in inputs]
    for k in range(20):
        assert out[k] == inputs[max(k - latency, 0)]


def test_latency_with_noise_returns_the_earlier_measurement() -> None:
    params = dataclasses.replace(PARAMS, latency_samples=2)
    delayed = ahrs(params, seed=5)
    direct = ahrs(dataclasses.replace(PARAMS, latency_samples=0), seed=5)
    inputs = [(0.1 * k, 0.0, 0.0) for k in range(10)]
    d = [delayed.sample(quat.IDENTITY, w) for w in inputs]
    m = [direct.sample(quat.IDENTITY, w) for w in inputs]
    assert d[2:] == m[:-2]
