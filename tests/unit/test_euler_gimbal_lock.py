"""ZYX Euler angles at pitch +-90 deg (gimbal lock) describe the same attitude."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot import quaternion as quat

ANGLE = st.floats(min_value=-179.0, max_value=179.0)


def same_attitude(a: quat.Quat, b: quat.Quat) -> bool:
    return abs(abs(float(np.dot(a, b))) - 1.0) < 1e-9


@pytest.mark.parametrize("pitch", [90.0, -90.0])
@given(roll=ANGLE, yaw=ANGLE)
def test_gimbal_lock_angles_give_back_the_attitude(pitch: float, roll: float,
                                                   yaw: float) -> None:
    q = quat.from_euler_deg((roll, pitch, yaw))
    for euler in (np.degrees(quat.to_euler_zyx(q)), np.degrees(quat.euler_zyx(q))):
        assert same_attitude(quat.from_euler_deg(tuple(euler)), q), euler
        assert euler[1] == pytest.approx(pitch, abs=1e-4) and euler[2] == 0.0


@given(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda v: math.hypot(*v) > 1e-3))
def test_any_attitude_round_trips(v: list[float]) -> None:
    q = tuple(x / math.hypot(*v) for x in v)
    for euler in (np.degrees(quat.to_euler_zyx(q)), np.degrees(quat.euler_zyx(q))):
        assert same_attitude(quat.from_euler_deg(tuple(euler)), q)  # type: ignore[arg-type]


def test_a_30_deg_roll_at_90_deg_pitch_is_kept() -> None:
    q = quat.from_euler_deg((30.0, 90.0, 0.0))
    assert np.degrees(quat.to_euler_zyx(q)) == pytest.approx([30.0, 90.0, 0.0], abs=1e-6)
