"""Piecewise reference profiles: steps, ramps, sinusoids, axis carry-over, thrust and hold."""

from __future__ import annotations

import math

import pytest

from autopilot import quaternion as quat
from sitl.reference_profile import Profile, Ramp, Segment, Sine
from sitl.scenarios import Reference

PERIOD_S = 1.0 / 76.0


def test_before_the_first_segment_level_zero_yaw_hover() -> None:
    p = Profile((Segment(2.0, roll_deg=20.0, thrust=0.6),))
    assert p.euler_deg(0.0) == (0.0, 0.0, 0.0)
    assert p.euler_deg(1.999) == (0.0, 0.0, 0.0)
    assert p.thrust(1.999) is None and not p.hold_height(1.999)
    assert p.euler_deg(2.0) == (20.0, 0.0, 0.0)
    assert p.thrust(2.0) == 0.6


def test_a_step_applies_from_the_sample_at_its_time_even_rounded_below() -> None:
    p = Profile((Segment(2.0, roll_deg=20.0),))
    t = 152 * PERIOD_S  # 2 s as k T: a hair below 2.0 in floating point
    assert t <= 2.0
    assert p.euler_deg(t)[0] == 20.0
    assert p.euler_deg(151 * PERIOD_S)[0] == 0.0


def test_axes_not_named_carry_over() -> None:
    p = Profile((Segment(0.0, roll_deg=10.0, pitch_deg=-5.0, yaw_deg=30.0),
                 Segment(3.0, pitch_deg=7.0)))
    assert p.euler_deg(4.0) == (10.0, 7.0, 30.0)


def test_sinusoid_phase_zero_at_its_start_and_keeps_running() -> None:
    sine = Sine(offset_deg=9.0, amplitude_deg=9.0, period_s=30.0)
    p = Profile((Segment(6.0, yaw_deg=sine), Segment(10.0, roll_deg=20.0)))
    assert p.euler_deg(6.0)[2] == pytest.approx(9.0)
    assert p.euler_deg(13.5)[2] == pytest.approx(18.0)  # a quarter period after 6 s
    assert p.euler_deg(13.5)[0] == 20.0


def test_ramp_from_the_value_the_axis_had_then_held() -> None:
    p = Profile((Segment(1.0, pitch_deg=4.0),
                 Segment(2.0, pitch_deg=Ramp(to_deg=10.0, ramp_s=3.0))))
    assert p.euler_deg(2.0)[1] == pytest.approx(4.0)
    assert p.euler_deg(3.5)[1] == pytest.approx(7.0)
    assert p.euler_deg(5.0)[1] == pytest.approx(10.0)
    assert p.euler_deg(50.0)[1] == pytest.approx(10.0)


def test_ramp_starts_from_a_running_sinusoid() -> None:
    sine = Sine(offset_deg=0.0, amplitude_deg=10.0, period_s=4.0)
    p = Profile((Segment(0.0, roll_deg=sine), Segment(1.0, roll_deg=Ramp(0.0, 2.0))))
    assert p.euler_deg(1.0)[0] == pytest.approx(10.0)  # the sine's crest at t = 1 s
    assert p.euler_deg(2.0)[0] == pytest.approx(5.0)
    assert p.euler_deg(3.0)[0] == pytest.approx(0.0)


def test_thrust_and_hold_persist_until_named_again() -> None:
    p = Profile((Segment(1.0, thrust=0.6), Segment(2.0, roll_deg=5.0),
                 Segment(3.0, hold_height=True), Segment(4.0, yaw_deg=1.0),
                 Segment(5.0, hold_height=False)))
    assert p.thrust(2.5) == 0.6 and not p.hold_height(2.5)
    assert p.hold_height(3.0) and p.hold_height(4.5) and p.thrust(4.5) is None
    assert not p.hold_height(5.0) and p.thrust(5.0) is None
    assert not p.constant_thrust


def test_constant_thrust_and_identity() -> None:
    assert Profile((Segment(2.0, roll_deg=0.0),)).is_identity
    assert Profile((Segment(2.0, roll_deg=0.0),)).constant_thrust
    assert Profile((Segment(0.0, thrust=0.7), Segment(3.0, thrust=0.7))).constant_thrust
    assert not Profile((Segment(1.0, thrust=0.7),)).constant_thrust  # hover before 1 s
    assert not Profile((Segment(1.0, yaw_deg=Sine(0.0, 1.0, 5.0)),)).is_identity
    assert not Profile((Segment(1.0, yaw_deg=Ramp(3.0, 1.0)),)).is_identity


def test_quaternion_is_the_euler_reference() -> None:
    p = Profile((Segment(0.0, roll_deg=20.0, pitch_deg=-10.0, yaw_deg=40.0),))
    assert p.quaternion(1.0) == quat.from_euler_deg((20.0, -10.0, 40.0))


def test_reference_has_the_same_interface() -> None:
    r = Reference(offset_deg=(0.0, 0.0, 9.0), amplitude_deg=(0.0, 0.0, 9.0), period_s=30.0)
    assert r.thrust(3.0) is None and not r.hold_height(3.0) and r.constant_thrust
    assert r.euler_deg(7.5)[2] == pytest.approx(18.0)


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"thrust": 0.5, "hold_height": True}, "exclude"),
    ({"thrust": 1.5}, "0..1"),
    ({"yaw_deg": Sine(0.0, 1.0, 0.0)}, "period_s"),
    ({"yaw_deg": Ramp(1.0, -1.0)}, "ramp_s"),
])
def test_segment_refuses_what_cannot_fly(kwargs: dict, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        Segment(1.0, **kwargs)


def test_profile_must_be_sorted() -> None:
    with pytest.raises(ValueError, match="sorted"):
        Profile((Segment(2.0, roll_deg=1.0), Segment(1.0, roll_deg=2.0)))
    assert math.isfinite(Profile(()).euler_deg(1.0)[0])
