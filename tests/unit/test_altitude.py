"""The baro height estimator (:mod:`autopilot.altitude`): its filter, validity and inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot import atmosphere
from autopilot.altitude import (
    BARO_TIMEOUT_US,
    HOME_ALT_M,
    HeightEstimate,
    baro_height_m,
    model_accel_up_m_s2,
)

DT_S = 1.0 / 76.0
DT_US = round(DT_S * 1e6)


def hpa_at(height_m: float) -> float:
    return atmosphere.pressure_pa(HOME_ALT_M + height_m) / 100.0


def run(est: HeightEstimate, heights: list[float], accel: float | None = None,
        t0_us: int = 0) -> tuple[HeightEstimate, list[HeightEstimate]]:
    out = []
    for k, h in enumerate(heights):
        est = est.update(DT_S, accel, h, t0_us + k * DT_US)
        out.append(est)
    return est, out


def test_baro_height_inverts_the_isa_and_refuses_bad_pressures() -> None:
    for h in (0.0, 10.0, -3.0, 1000.0):
        assert baro_height_m(hpa_at(h)) == pytest.approx(h, abs=1e-6)
    for bad in (0.0, -1.0, math.nan, math.inf, 100.0, 2000.0):
        assert baro_height_m(bad) is None


def test_first_sample_initialises_then_validity_times_out() -> None:
    est = HeightEstimate()
    assert not est.valid(0)
    assert est.update(DT_S, None, None, 0) == est  # nothing to predict from
    est = est.update(DT_S, None, 7.5, 1_000_000)
    assert (est.height_m, est.climb_m_s, est.valid(1_000_000)) == (7.5, 0.0, True)
    assert est.valid(1_000_000 + BARO_TIMEOUT_US)
    assert not est.valid(1_000_001 + BARO_TIMEOUT_US)
    assert not est.valid(999_999)  # a clock that went back


def test_a_slow_baro_stays_valid_between_its_samples() -> None:
    est = HeightEstimate()
    for k in range(4):  # 0.5 Hz: a sample every 2 s
        est = est.update(DT_S, None, 3.0, k * 2_000_000)
    assert est.interval_us == 2_000_000
    assert est.valid(3 * 2_000_000 + 5_999_000)
    assert not est.valid(3 * 2_000_000 + 6_000_001)


def test_converges_on_a_noisy_constant_height_with_little_climb_noise() -> None:
    rng = np.random.default_rng(3)
    sigma = 0.3  # m: about 3.5 Pa, worse than PX4 SITL's 1 Pa
    truth = 12.0
    est, hist = run(HeightEstimate().update(DT_S, None, 10.0, 0),
                    list(truth + sigma * rng.standard_normal(76 * 20)), accel=0.0, t0_us=DT_US)
    late = hist[76 * 10:]
    heights = np.array([e.height_m for e in late])
    climbs = np.array([e.climb_m_s for e in late])
    assert abs(heights.mean() - truth) < 0.05
    assert heights.std() < 0.5 * sigma  # filtered
    assert climbs.std() < 0.15 and abs(climbs.mean()) < 0.05


def test_tracks_a_climb_without_lag_and_learns_the_model_error() -> None:
    # The vehicle climbs at 1 m/s; the thrust model claims 0.5 m/s^2 up (a wrong hover
    # thrust): the bias state learns -0.5 and the climb estimate is the true one.
    est = HeightEstimate().update(DT_S, 0.5, 0.0, 0)
    n = 76 * 30
    est, _ = run(est, [k * DT_S for k in range(1, n)], accel=0.5, t0_us=DT_US)
    t_end = (n - 1) * DT_S
    assert est.climb_m_s == pytest.approx(1.0, abs=0.01)
    assert est.height_m == pytest.approx(t_end, abs=0.01)
    assert est.bias_m_s2 == pytest.approx(-0.5, abs=0.01)


def test_the_model_carries_the_fast_part_between_baro_samples() -> None:
    # No baro for 0.5 s while the model says 2 m/s^2 up: the prediction integrates it.
    est = HeightEstimate().update(DT_S, 0.0, 5.0, 0)
    for k in range(1, 39):
        est = est.update(DT_S, 2.0, None, k * DT_US)
    assert est.climb_m_s == pytest.approx(2.0 * 38 * DT_S, rel=1e-9)
    assert est.height_m > 5.0 + 0.2


def test_without_the_model_the_bias_is_the_acceleration() -> None:
    # Disarmed (no model): b is the vertical acceleration itself; a falling vehicle's
    # baro heights are tracked without lag once b has learnt -g.
    est = HeightEstimate().update(DT_S, None, 100.0, 0)
    assert est.update(DT_S, None, 99.0, DT_US) == est.update(DT_S, 0.0, 99.0, DT_US)
    g = 9.81
    for k in range(1, 76 * 8):
        t = k * DT_S
        est = est.update(DT_S, None, 100.0 - 0.5 * g * t * t, k * DT_US)
    t = (76 * 8 - 1) * DT_S
    assert est.bias_m_s2 == pytest.approx(-g, abs=0.05)
    assert est.climb_m_s == pytest.approx(-g * t, abs=0.1)  # within g dt of the truth


def test_a_jump_beyond_50_m_restarts_at_the_measurement() -> None:
    est = HeightEstimate().update(DT_S, 0.0, 10.0, 0)
    est = est.update(DT_S, 0.0, 500.0, DT_US)
    assert (est.height_m, est.climb_m_s, est.bias_m_s2) == (500.0, 0.0, 0.0)


def test_model_acceleration() -> None:
    assert model_accel_up_m_s2(4.59, 1.0, 0.46789, 9.81) == pytest.approx(0.0, abs=1e-3)
    assert model_accel_up_m_s2(0.0, 1.0, 0.5, 9.81) == -9.81
    assert model_accel_up_m_s2(10.0, 0.5, 1.0, 9.81) == pytest.approx(5.0 - 9.81)


def test_a_burst_after_a_stall_corrects_by_the_samples_own_times() -> None:
    # Real time: after a stall, 4 s of a 19 Hz baro arrive at once (one autopilot time);
    # weighted by their own times (4 periods each) they pull the estimate to the baro.
    est = HeightEstimate().update(DT_S, 0.0, 10.0, 0, sample_us=0)
    for k in range(1, 76):
        est = est.update(DT_S, 0.0, 12.0, 1_000_000, sample_us=4 * k * DT_US)
    assert est.height_m == pytest.approx(12.0, abs=0.05)
    assert est.interval_us == 4 * DT_US
    # without their times, arrival times all equal: one period each, still finite
    same = HeightEstimate().update(DT_S, 0.0, 10.0, 0)
    for _ in range(1, 76):
        same = same.update(DT_S, 0.0, 12.0, 0)
    assert 10.0 < same.height_m < est.height_m + 0.5
