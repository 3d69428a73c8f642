"""The mixer N of eq. (42), the torque bounds (43) and the allocation policy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from airframe.mixer import QuadrotorGeometry
from airframe.vehicle import load_vehicle
from autopilot.law import Gains

VEHICLE = load_vehicle()
GEO = VEHICLE.geometry
B = GEO.thrust_coeff_n_s2
K = GEO.drag_coeff_nm_s2
DB = GEO.arm_length_m * B
TOP = GEO.max_speed_rad_s**2
HOVER_N = VEHICLE.hover_thrust_n
# Matrix N of eq. (42): (Gamma1, Gamma2, Gamma3, T) = N sr
N = np.array([[0.0, DB, 0.0, -DB], [DB, 0.0, -DB, 0.0], [K, -K, K, -K], [B, B, B, B]])

speeds_sq = st.tuples(*[st.floats(0.0, TOP)] * 4)


def test_paper_geometry() -> None:
    assert GEO.arm_length_m == 0.225
    assert GEO.thrust_coeff_n_s2 == 2.91e-5
    assert GEO.drag_coeff_nm_s2 == 1.14e-6
    assert GEO.max_speed_rad_s == 260.0


def test_torque_bounds_eq43() -> None:
    g1, g2, g3 = GEO.torque_bounds_nm()
    # d b s_max^2 = 0.225 * 2.91e-5 * 260^2 and 2 k s_max^2 = 2 * 1.14e-6 * 260^2
    assert g1 == pytest.approx(0.442611, rel=1e-12)
    assert g2 == pytest.approx(0.442611, rel=1e-12)
    assert g3 == pytest.approx(0.154128, rel=1e-12)
    # eq. (43) rounds them down to 0.40 / 0.40 / 0.15: the law's bounds are achievable.
    for bound, law_bound in zip((g1, g2, g3), Gains.paper().gamma_max_nm, strict=True):
        assert bound >= law_bound


def test_hover_speed() -> None:
    assert HOVER_N == pytest.approx(4.59, abs=1e-4)
    s = GEO.hover_speed_rad_s(HOVER_N)
    assert s == pytest.approx(199.0, abs=1.0)
    assert 4.0 * B * s * s == pytest.approx(HOVER_N, rel=1e-14)
    assert GEO.hover_speed_rad_s(-1.0) == 0.0


def test_max_thrust_is_four_rotors_at_full_speed() -> None:
    assert GEO.hover_speed_rad_s(GEO.max_thrust_n) == pytest.approx(GEO.max_speed_rad_s,
                                                                    rel=1e-14)
    full = GEO.allocate((0.0, 0.0, 0.0), 10.0 * GEO.max_thrust_n)
    assert full.limited and full.speeds_sq == (TOP,) * 4
    assert full.thrust_n == pytest.approx(GEO.max_thrust_n, rel=1e-14)


def test_geometry_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="arm_length_m"):
        QuadrotorGeometry(0.0, B, K, 260.0)
    with pytest.raises(ValueError, match="max_speed_rad_s"):
        QuadrotorGeometry(0.225, B, K, math.nan)


@settings(max_examples=200, deadline=None)
@given(speeds_sq)
def test_mix_is_matrix_n_eq42(sr: tuple) -> None:
    np.testing.assert_allclose(GEO.mix(sr), N @ np.array(sr), rtol=1e-12, atol=1e-15)


def test_mix_rotor_directions() -> None:
    # Rotor 2 (left) up: positive roll; rotor 1 (front) up: positive pitch (nose up);
    # rotors 1 and 3 (counter-clockwise) faster: positive yaw (39)-(41).
    base = 30000.0
    g1, g2, g3, t = GEO.mix((base, base + 100.0, base, base))
    assert g1 > 0 and g2 == 0 and g3 < 0
    g1, g2, g3, t = GEO.mix((base + 100.0, base, base, base))
    assert g1 == 0 and g2 > 0 and g3 > 0


# --- feasible demands are reproduced exactly ----------------------------------------------


def assert_reproduced(gamma: tuple, thrust: float) -> None:
    alloc = GEO.allocate(gamma, thrust)
    out = GEO.mix(alloc.speeds_sq)
    np.testing.assert_allclose(out[0:3], gamma, rtol=0, atol=1e-9)
    assert out[3] == pytest.approx(thrust, abs=1e-9)
    np.testing.assert_allclose(alloc.gamma_nm, gamma, rtol=0, atol=1e-9)
    assert alloc.thrust_n == pytest.approx(thrust, abs=1e-9)
    assert alloc.limited is False


@settings(max_examples=300, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.05, 0.05),
       st.floats(0.95, 1.05))
def test_allocate_reproduces_feasible_demands_near_hover(g1: float, g2: float, g3: float,
                                                         thrust_scale: float) -> None:
    # Within 5 % of hover thrust and |Gamma1,2| <= 0.3 N m the roll/pitch differentials fit
    # around the collective by themselves (c +- a within [0, s_max^2]).
    thrust = thrust_scale * HOVER_N
    exact = np.linalg.solve(N, [g1, g2, g3, thrust])
    assume(np.all(exact >= 0.0) and np.all(exact <= TOP))
    assert_reproduced((g1, g2, g3), thrust)


@settings(max_examples=300, deadline=None)
@given(speeds_sq)
def test_allocate_reproduces_every_feasible_demand(sr: tuple) -> None:
    # Any (Gamma, T) that some rotor speeds in [0, s_max] produce must come back unchanged:
    # the policy is documented for demands that "do not fit 0 <= s_i <= s_max" only.
    g1, g2, g3, thrust = GEO.mix(sr)
    assert_reproduced((g1, g2, g3), thrust)


def test_allocate_feasible_pitch_with_yaw_above_hover() -> None:
    # Found by hypothesis: T = 5.45 N (1.19 m g), pitch 0.281 N m, yaw -0.031 N m is feasible
    # (rotor speeds squared below) but the collective alone cannot hold the pitch spread.
    g = (0.0, 0.28125, -0.03125)
    thrust = 1.1875 * HOVER_N
    exact = np.linalg.solve(N, [*g, thrust])
    assert np.all(exact >= 0.0) and np.all(exact <= TOP)
    assert_reproduced(g, thrust)


def test_allocate_feasible_roll_with_yaw_at_hover() -> None:
    # A feasible demand near hover: roll 0.399 N m with a small yaw torque, T = 4.51 N
    # (rotor speeds squared 41000, 67000, 41000, 6000, all within [0, 260^2]).
    sr = (41000.0, 67000.0, 41000.0, 6000.0)
    g1, g2, g3, thrust = GEO.mix(sr)
    assert_reproduced((g1, g2, g3), thrust)


# --- the allocation policy for infeasible demands -----------------------------------------


@settings(max_examples=500, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.5, 0.5), st.floats(-1.0, 12.0))
def test_allocation_policy(g1: float, g2: float, g3: float, thrust: float) -> None:
    alloc = GEO.allocate((g1, g2, g3), thrust)
    sr = np.array(alloc.speeds_sq)
    assert np.all(sr >= 0.0) and np.all(sr <= TOP)
    out = GEO.mix(alloc.speeds_sq)
    np.testing.assert_allclose(out[0:3], alloc.gamma_nm, rtol=0, atol=1e-12)
    assert out[3] == pytest.approx(alloc.thrust_n, abs=1e-12)
    a1, a2, a3 = alloc.gamma_nm
    limit = DB * TOP
    # 1. roll and pitch first: achieved (clipped to +-d b s_max^2) whatever thrust and yaw.
    assert a1 == pytest.approx(max(-limit, min(limit, g1)), abs=1e-9)
    assert a2 == pytest.approx(max(-limit, min(limit, g2)), abs=1e-9)
    # 2. thrust: the feasible collective nearest the demand, given the achieved roll/pitch
    # and some yaw between 0 and the demand (brute force over the yaw segment).
    p, r = abs(a2) / (2.0 * DB), abs(a1) / (2.0 * DB)
    c = max(thrust, 0.0) / (4.0 * B)
    ys = np.linspace(0.0, g3 / (4.0 * K), 4001)
    c_lo = np.maximum(p - ys, r + ys).min()
    c_hi = (TOP - np.maximum(p + ys, r - ys)).max()
    c_ok = min(max(c, c_lo), c_hi)
    grid_step = abs(ys[1] - ys[0])
    assert alloc.thrust_n == pytest.approx(4.0 * B * c_ok, abs=4.0 * B * (grid_step + 1e-6 * TOP))
    # 3. yaw last: never amplified, never reversed.
    assert abs(a3) <= abs(g3) + 1e-12
    for demand, achieved in zip((g1, g2, g3), (a1, a2, a3), strict=True):
        # sign never opposite (beyond the 1e-17 N m rounding of the mixer's sums)
        assert achieved == 0.0 or abs(achieved) < 1e-15 or demand * achieved > 0.0
    changed = (abs(a1 - g1) > 1e-9 or abs(a2 - g2) > 1e-9 or abs(a3 - g3) > 1e-9
               or abs(alloc.thrust_n - max(thrust, 0.0)) > 1e-9)
    if changed:
        assert alloc.limited is True


def test_yaw_sacrificed_first_at_hover() -> None:
    alloc = GEO.allocate((0.0, 0.0, 0.15), HOVER_N)
    assert alloc.limited is True
    assert 0.0 < alloc.gamma_nm[2] < 0.15
    # the yaw room at hover: 4 k min(c, s_max^2 - c) with c = T / 4b
    c = HOVER_N / (4.0 * B)
    assert alloc.gamma_nm[2] == pytest.approx(4.0 * K * min(c, TOP - c), rel=1e-12)
    assert alloc.gamma_nm[0] == 0.0 and alloc.gamma_nm[1] == 0.0
    assert alloc.thrust_n == pytest.approx(HOVER_N, rel=1e-12)
    neg = GEO.allocate((0.0, 0.0, -0.15), HOVER_N)
    assert neg.gamma_nm[2] == pytest.approx(-alloc.gamma_nm[2], rel=1e-12)


def test_yaw_sacrificed_but_roll_pitch_and_thrust_kept() -> None:
    alloc = GEO.allocate((0.2, -0.15, 0.15), HOVER_N)
    assert alloc.limited is True
    assert alloc.gamma_nm[0] == pytest.approx(0.2, abs=1e-12)
    assert alloc.gamma_nm[1] == pytest.approx(-0.15, abs=1e-12)
    assert alloc.thrust_n == pytest.approx(HOVER_N, rel=1e-12)
    assert 0.0 <= alloc.gamma_nm[2] < 0.15
    assert max(alloc.speeds_sq) == pytest.approx(TOP) or min(alloc.speeds_sq) == pytest.approx(0)


def test_full_roll_moves_thrust_not_roll() -> None:
    # roll 0.40 N m at hover does not fit: the thrust gives way, the roll does not.
    alloc = GEO.allocate((0.40, 0.0, 0.0), HOVER_N)
    assert alloc.limited is True
    assert alloc.gamma_nm[0] == pytest.approx(0.40, abs=1e-12)
    assert alloc.thrust_n < HOVER_N
    assert max(alloc.speeds_sq) == pytest.approx(TOP)
    # beyond the pair's range: clipped to d b s_max^2 with one rotor stopped
    big = GEO.allocate((-5.0, 0.0, 0.0), HOVER_N)
    assert big.gamma_nm[0] == pytest.approx(-DB * TOP, rel=1e-12)
    assert big.speeds_sq[1] == pytest.approx(0.0, abs=1e-9)
    assert big.speeds_sq[3] == pytest.approx(TOP, rel=1e-12)


@pytest.mark.parametrize(
    ("gamma", "thrust"),
    [((math.nan, 0.0, 0.0), HOVER_N), ((0.0, math.nan, 0.0), HOVER_N),
     ((0.0, 0.0, math.inf), HOVER_N), ((0.1, 0.0, 0.0), math.nan),
     ((0.1, 0.0, 0.0), math.inf)],
)
def test_non_finite_demand_stops_rotors(gamma: tuple, thrust: float) -> None:
    alloc = GEO.allocate(gamma, thrust)
    assert alloc.speeds_sq == (0.0, 0.0, 0.0, 0.0)
    assert alloc.gamma_nm == (0.0, 0.0, 0.0)
    assert alloc.thrust_n == 0.0
    assert alloc.limited is True


# --- motor commands -----------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(speeds_sq)
def test_commands_round_trip(sr: tuple) -> None:
    u = GEO.commands_from_speeds_sq(sr)
    assert all(0.0 <= x <= 1.0 for x in u)
    s = GEO.speeds_from_commands(u)
    np.testing.assert_allclose(np.square(s), sr, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(s, np.sqrt(sr), rtol=1e-14, atol=1e-12)


def test_speeds_from_commands_clips() -> None:
    s = GEO.speeds_from_commands((-0.5, 1.5, math.nan, 0.25))
    assert s == (0.0, 260.0, 0.0, 65.0)
    s = GEO.speeds_from_commands((math.inf, -math.inf, 0.0, 1.0))
    assert s == (260.0, 0.0, 0.0, 260.0)


def test_hover_commands() -> None:
    alloc = GEO.allocate((0.0, 0.0, 0.0), HOVER_N)
    assert alloc.limited is False
    u = GEO.commands_from_speeds_sq(alloc.speeds_sq)
    expected = GEO.hover_speed_rad_s(HOVER_N) / 260.0
    np.testing.assert_allclose(u, [expected] * 4, rtol=1e-14)


def test_controller_step_is_law_then_allocation() -> None:
    from autopilot.controller import AttitudeController
    from autopilot.law import BoundedLaw

    law = BoundedLaw(Gains.paper())
    ctrl = AttitudeController(law, GEO)
    q, w = (0.95, 0.2, -0.2, 0.1), (0.3, -0.4, 1.0)
    out = ctrl.step(q, w, thrust_n=HOVER_N)
    assert out.law == law.torque(q, w)
    assert out.allocation == GEO.allocate(out.law.gamma_nm, HOVER_N)
    assert out.motor_commands == GEO.commands_from_speeds_sq(out.allocation.speeds_sq)
    # a faulty sample commands zero torque at the requested thrust
    bad = ctrl.step((math.nan, 0.0, 0.0, 0.0), w, thrust_n=HOVER_N)
    assert bad.law.fault is True
    assert bad.allocation.gamma_nm == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert bad.allocation.thrust_n == pytest.approx(HOVER_N, rel=1e-12)
