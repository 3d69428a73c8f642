"""Sticks to setpoints (autopilot.manual): PX4's tilt, heading, thrust and climb-rate maps."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot import quaternion as quat
from autopilot.manual import (
    CENTRED,
    YAW_RATE_MARGIN,
    ManualConfig,
    Sticks,
    climb_rate_m_s,
    manual_setpoint,
    stabilized_thrust,
    tilt_quaternion,
    wrap_pi,
)

CFG = ManualConfig(tilt_max_deg=35.0, yaw_rate_max_deg_s=150.0, hover_thrust=0.5,
                   z_vel_max_up_m_s=3.0, z_vel_max_dn_m_s=1.5, hold_dz=0.1)
DT = 1.0 / 76.0


def euler_deg(q: quat.Quat) -> tuple[float, float, float]:
    return tuple(math.degrees(a) for a in quat.euler_zyx(q))  # type: ignore[return-value]


def tilt_deg(q: quat.Quat) -> float:
    """Angle between the body z axis and the vertical."""
    zb = quat.body_to_ned(q, (0.0, 0.0, 1.0))
    return math.degrees(math.acos(max(-1.0, min(1.0, zb[2]))))


def test_centred_sticks_hold_level_heading_hover() -> None:
    sp = manual_setpoint(CENTRED, 0.3, DT, CFG)
    assert sp.yaw_sp_rad == pytest.approx(0.3)
    roll, pitch, yaw = euler_deg(sp.q_ref)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert yaw == pytest.approx(math.degrees(0.3))
    assert sp.thrust == pytest.approx(CFG.hover_thrust)
    assert sp.climb_rate_m_s == 0.0


@pytest.mark.parametrize(("y", "roll_deg"), [(0.5, 17.5), (1.0, 35.0), (-0.5, -17.5)])
def test_roll_stick_is_a_fraction_of_the_tilt_max(y: float, roll_deg: float) -> None:
    roll, pitch, yaw = euler_deg(manual_setpoint(Sticks(0.0, y, 0.5, 0.0), 0.0, DT, CFG).q_ref)
    assert roll == pytest.approx(roll_deg, abs=1e-9)
    assert pitch == pytest.approx(0.0, abs=1e-9)
    assert yaw == pytest.approx(0.0, abs=1e-9)


def test_forward_stick_pitches_nose_down() -> None:
    roll, pitch, _ = euler_deg(manual_setpoint(Sticks(0.3, 0.0, 0.5, 0.0), 0.0, DT, CFG).q_ref)
    assert pitch == pytest.approx(-0.3 * 35.0, abs=1e-9)
    assert roll == pytest.approx(0.0, abs=1e-9)
    # Nose down: the body x axis points below the horizon (NED z positive).
    q = manual_setpoint(Sticks(0.3, 0.0, 0.5, 0.0), 0.0, DT, CFG).q_ref
    assert quat.body_to_ned(q, (1.0, 0.0, 0.0))[2] > 0.1


def test_diagonal_is_limited_to_the_tilt_max_in_its_direction() -> None:
    q = manual_setpoint(Sticks(1.0, 1.0, 0.5, 0.0), 0.0, DT, CFG).q_ref
    assert tilt_deg(q) == pytest.approx(35.0, abs=1e-9)
    # The tilt axis bisects roll right (+x axis) and nose down (-y axis).
    assert q[1] == pytest.approx(-q[2]) and q[1] > 0.0
    half = manual_setpoint(Sticks(0.3, 0.4, 0.5, 0.0), 0.0, DT, CFG).q_ref
    assert tilt_deg(half) == pytest.approx(0.5 * 35.0, abs=1e-9)


def test_tilt_keeps_the_heading_setpoint() -> None:
    q = manual_setpoint(Sticks(0.0, 0.5, 0.5, 0.0), 1.0, DT, CFG).q_ref
    roll, _, yaw = euler_deg(q)
    assert roll == pytest.approx(17.5, abs=1e-9)
    assert yaw == pytest.approx(math.degrees(1.0), abs=1e-9)


def test_yaw_stick_integrates_the_heading_at_the_rate() -> None:
    yaw, sticks = 0.0, Sticks(0.0, 0.0, 0.5, 0.5)
    for _ in range(76):
        yaw = manual_setpoint(sticks, yaw, DT, CFG).yaw_sp_rad
    assert math.degrees(yaw) == pytest.approx(75.0, rel=1e-9)
    for _ in range(76 * 2):
        yaw = manual_setpoint(sticks, yaw, DT, CFG).yaw_sp_rad
    # 225 deg turned: wrapped to -135 deg.
    assert math.degrees(yaw) == pytest.approx(-135.0, rel=1e-9)
    yaw = manual_setpoint(Sticks(0.0, 0.0, 0.5, -1.0), 0.0, 0.1, CFG).yaw_sp_rad
    assert math.degrees(yaw) == pytest.approx(-15.0)


def test_yaw_rate_is_limited_to_what_the_law_can_follow() -> None:
    cfg = ManualConfig(35.0, 150.0, 0.5, 3.0, 1.5, 0.1,
                       yaw_rate_limit_deg_s=YAW_RATE_MARGIN * math.degrees(1.74))
    yaw = manual_setpoint(Sticks(0.0, 0.0, 0.5, 1.0), 0.0, 0.1, cfg).yaw_sp_rad
    assert math.degrees(yaw) == pytest.approx(0.1 * 0.9 * math.degrees(1.74))
    # Below the limit the rate is PX4's, r x MPC_MAN_Y_MAX: a half stick is 75 deg/s.
    yaw = manual_setpoint(Sticks(0.0, 0.0, 0.5, -0.5), 0.0, 0.1, cfg).yaw_sp_rad
    assert math.degrees(yaw) == pytest.approx(-0.5 * 0.1 * 150.0)
    yaw = manual_setpoint(Sticks(0.0, 0.0, 0.5, -0.7), 0.0, 0.1, cfg).yaw_sp_rad
    assert math.degrees(yaw) == pytest.approx(-0.1 * 89.72, rel=1e-3)  # 105 -> 89.7
    # With MPC_MAN_Y_MAX below the limit, the stick's rate is MPC_MAN_Y_MAX's.
    slow = ManualConfig(35.0, 60.0, 0.5, 3.0, 1.5, 0.1, yaw_rate_limit_deg_s=89.72)
    yaw = manual_setpoint(Sticks(0.0, 0.0, 0.5, 1.0), 0.0, 0.1, slow).yaw_sp_rad
    assert math.degrees(yaw) == pytest.approx(6.0)


def test_stabilized_thrust_curve_through_hover() -> None:
    cfg = ManualConfig(35.0, 150.0, 0.4, 3.0, 1.0, 0.1, thrust_min=0.08, thrust_max=0.9)
    assert stabilized_thrust(0.0, cfg) == pytest.approx(0.08)
    assert stabilized_thrust(0.25, cfg) == pytest.approx(0.24)
    assert stabilized_thrust(0.5, cfg) == pytest.approx(0.4)
    assert stabilized_thrust(0.75, cfg) == pytest.approx(0.65)
    assert stabilized_thrust(1.0, cfg) == pytest.approx(0.9)
    assert stabilized_thrust(0.0, CFG) == 0.0 and stabilized_thrust(1.0, CFG) == 1.0


def test_climb_rate_deadzone_and_limits() -> None:
    # z within 0.5 +- 0.05 is inside the 0.1 deadzone (stick s = 2 z - 1 = +-0.1).
    for z in (0.46, 0.5, 0.54):
        assert climb_rate_m_s(z, CFG) == 0.0
    assert climb_rate_m_s(1.0, CFG) == pytest.approx(3.0)
    assert climb_rate_m_s(0.0, CFG) == pytest.approx(-1.5)
    # Half up: s = 0.5 -> (0.5 - 0.1) / 0.9 of the max, positive up.
    assert climb_rate_m_s(0.75, CFG) == pytest.approx(3.0 * 0.4 / 0.9)
    assert climb_rate_m_s(0.25, CFG) == pytest.approx(-1.5 * 0.4 / 0.9)
    assert manual_setpoint(Sticks(0.0, 0.0, 1.0, 0.0), 0.0, DT, CFG).climb_rate_m_s == 3.0
    no_dz = ManualConfig(35.0, 150.0, 0.5, 3.0, 1.5, 0.0)
    assert climb_rate_m_s(0.75, no_dz) == pytest.approx(1.5)


def test_out_of_range_and_nan_are_clamped() -> None:
    wild = manual_setpoint(Sticks(5.0, -7.0, 3.0, 9.0), 0.0, DT, CFG)
    assert tilt_deg(wild.q_ref) == pytest.approx(35.0, abs=1e-9)
    assert wild.thrust == 1.0
    assert math.degrees(wild.yaw_sp_rad) == pytest.approx(150.0 * DT)
    nan = manual_setpoint(Sticks(math.nan, math.nan, math.nan, math.nan), 0.2, DT, CFG)
    assert nan.q_ref == manual_setpoint(CENTRED, 0.2, DT, CFG).q_ref
    assert nan.thrust == pytest.approx(0.5) and nan.climb_rate_m_s == 0.0


def test_wrap_pi() -> None:
    assert wrap_pi(0.5) == 0.5
    assert wrap_pi(math.pi) == pytest.approx(-math.pi)
    assert wrap_pi(3 * math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert wrap_pi(-math.pi - 0.1) == pytest.approx(math.pi - 0.1)


sticks_st = st.builds(Sticks, st.floats(-1, 1), st.floats(-1, 1), st.floats(0, 1),
                      st.floats(-1, 1))


@given(sticks_st, st.floats(-math.pi, math.pi), st.floats(0.0, 0.1))
def test_reference_is_unit_bounded_and_keeps_the_heading(s: Sticks, yaw: float, dt: float
                                                         ) -> None:
    sp = manual_setpoint(s, yaw, dt, CFG)
    assert quat.norm(sp.q_ref) == pytest.approx(1.0, abs=1e-12)
    assert tilt_deg(sp.q_ref) <= 35.0 + 1e-9
    assert 0.0 <= sp.thrust <= 1.0
    assert -1.5 <= sp.climb_rate_m_s <= 3.0
    assert -math.pi <= sp.yaw_sp_rad < math.pi
    # The tilt is about a horizontal body axis: the heading of the body z-less frame is
    # the setpoint (q_ref = q_z(yaw_sp) q_tilt, q_tilt with no z component).
    qz = (math.cos(0.5 * sp.yaw_sp_rad), 0.0, 0.0, math.sin(0.5 * sp.yaw_sp_rad))
    q_tilt = quat.multiply(quat.conjugate(qz), sp.q_ref)
    assert abs(q_tilt[3]) < 1e-12
    assert q_tilt == pytest.approx(tilt_quaternion(s.x, s.y, math.radians(35.0)), abs=1e-12)
