"""The vertical controller (:mod:`autopilot.vertical`): (V1)-(V5), limits, anti-windup."""

from __future__ import annotations

import math

import pytest

from autopilot import quaternion as quat
from autopilot.vertical import (
    LOCK_CLIMB_M_S,
    VerticalConfig,
    VerticalState,
    cos_tilt,
    vertical_step,
)

CFG = VerticalConfig(hover_thrust=0.58)
DT = 1.0 / 76.0


def step(state: VerticalState, cmd: float = 0.0, h: float = 10.0, v: float = 0.0,
         c: float = 1.0, cfg: VerticalConfig = CFG) -> tuple[VerticalState, object]:
    return vertical_step(state, cfg, climb_cmd_m_s=cmd, height_m=h, climb_m_s=v,
                         cos_tilt_=c, dt_s=DT)


def test_hover_at_the_setpoint_is_the_hover_thrust() -> None:
    state, out = step(VerticalState.holding(10.0))
    assert out.thrust == pytest.approx(0.58) and out.climb_sp_m_s == 0.0
    assert state.height_sp_m == 10.0 and not out.saturated


def test_tilt_compensation_is_bounded_at_60_deg() -> None:
    q30 = quat.from_euler_deg((30.0, 0.0, 0.0))
    assert cos_tilt(q30) == pytest.approx(math.cos(math.radians(30.0)))
    _, out = step(VerticalState.holding(10.0), c=cos_tilt(q30))
    assert out.thrust == pytest.approx(0.58 / math.cos(math.radians(30.0)))
    cfg = VerticalConfig(hover_thrust=0.3)
    _, at60 = step(VerticalState.holding(10.0), c=0.5, cfg=cfg)
    _, at80 = step(VerticalState.holding(10.0), c=math.cos(math.radians(80.0)), cfg=cfg)
    _, upside_down = step(VerticalState.holding(10.0), c=-1.0, cfg=cfg)
    assert at60.thrust == at80.thrust == upside_down.thrust == pytest.approx(0.6)
    _, nan = step(VerticalState.holding(10.0), c=math.nan)
    assert nan.thrust == pytest.approx(0.58)


def test_height_error_to_climb_rate_clipped_to_the_limits() -> None:
    _, low = step(VerticalState.holding(10.0), h=9.5)
    assert low.climb_sp_m_s == pytest.approx(CFG.z_p * 0.5)
    _, far_low = step(VerticalState.holding(10.0), h=0.0)
    _, far_high = step(VerticalState.holding(10.0), h=30.0)
    assert far_low.climb_sp_m_s == CFG.vel_max_up_m_s
    assert far_high.climb_sp_m_s == -CFG.vel_max_dn_m_s
    _, cmd = step(VerticalState(), cmd=99.0)
    assert cmd.climb_sp_m_s == CFG.vel_max_up_m_s


def test_thrust_limits_and_anti_windup() -> None:
    state = VerticalState()
    for _ in range(200):  # far below, climbing slowly: saturated at MPC_THR_MAX
        state, out = step(state, cmd=3.0, v=0.0)
        assert out.thrust <= CFG.thr_max and out.saturated
    assert state.integral_m_s2 == 0.0  # never integrated into the saturation
    for _ in range(200):  # commanded down hard: MPC_THR_MIN, still no windup
        state, out = step(state, cmd=-1.5, v=3.0)
        assert out.thrust == CFG.thr_min
    assert state.integral_m_s2 == 0.0
    state, out = step(state, cmd=0.5, v=0.4)  # not saturated: integrates
    assert state.integral_m_s2 == pytest.approx(CFG.vel_i_acc * 0.1 * DT)
    assert CFG.thr_min < out.thrust < CFG.thr_max


def test_a_centred_stick_brakes_then_locks_the_height() -> None:
    state, out = step(VerticalState(), cmd=2.0, h=10.0, v=2.0)
    assert state.height_sp_m is None and out.climb_sp_m_s == 2.0
    state, out = step(state, cmd=0.0, h=11.0, v=1.0)  # still moving: brake, not locked
    assert state.height_sp_m is None and out.climb_sp_m_s == 0.0
    state, out = step(state, cmd=0.0, h=11.3, v=LOCK_CLIMB_M_S / 2)
    assert state.height_sp_m == 11.3
    state, out = step(state, cmd=0.0, h=11.2, v=0.0)
    assert out.climb_sp_m_s == pytest.approx(CFG.z_p * 0.1)
    state, _ = step(state, cmd=-0.5)  # the stick again: the lock is released
    assert state.height_sp_m is None


def point_mass(true_hover: float, cfg: VerticalConfig, seconds: float, h0: float,
               state: VerticalState) -> list[float]:
    """A vertical point mass: a = g (T / true_hover - 1), T held one period."""
    h, v, out = h0, 0.0, []
    for _ in range(round(seconds / DT)):
        state, o = vertical_step(state, cfg, climb_cmd_m_s=0.0, height_m=h, climb_m_s=v,
                                 cos_tilt_=1.0, dt_s=DT)
        a = cfg.gravity_m_s2 * (o.thrust / true_hover - 1.0)
        h, v = h + v * DT + 0.5 * a * DT * DT, v + a * DT
        out.append(h)
    return out


def test_closed_loop_holds_against_a_wrong_hover_thrust_and_recovers_a_step() -> None:
    # MPC_THR_HOVER 0.5 against a true 0.58: the integrator takes up the difference.
    hist = point_mass(0.58, VerticalConfig(hover_thrust=0.5), 20.0, 10.0,
                      VerticalState.holding(10.0))
    assert abs(hist[-1] - 10.0) < 0.01
    assert min(hist) > 10.0 - 0.5  # the sag before the integrator catches up
    # A 2 m step of the setpoint: reached, overshoot small (no windup at the limits).
    hist = point_mass(0.58, CFG, 15.0, 8.0, VerticalState.holding(10.0))
    assert abs(hist[-1] - 10.0) < 0.01
    assert max(hist) - 10.0 < 0.2
    t90 = next(i for i, h in enumerate(hist) if h >= 9.8) * DT
    assert t90 < 4.0
