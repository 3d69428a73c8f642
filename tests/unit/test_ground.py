"""Tests of the ground contact model (sitl.ground)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from sitl.ground import AIRBORNE, ContactEvent, Ground, contact, rest_pose
from sitl.plant import Plant
from sitl.quadrotor import Quadrotor

VEHICLE = load_vehicle()
WEIGHT = VEHICLE.hover_thrust_n
ROTORS = [150.0, 160.0, 170.0, 180.0]


def state(z: float, *, euler_deg: tuple[float, float, float] = (10.0, -5.0, 40.0),
          v: tuple[float, float, float] = (1.0, -2.0, 3.0)) -> list[float]:
    return [2.0, -3.0, z, *v, *quat.from_euler_deg(euler_deg), 0.5, -0.4, 0.3, *ROTORS]


finite = st.floats(-1e3, 1e3, allow_nan=False)


@given(z=st.floats(-1e4, 0.0), x=finite, vz=finite, w=finite)
def test_airborne_state_is_untouched(z: float, x: float, vz: float, w: float) -> None:
    y = state(z, v=(x, 0.0, vz))
    y[10] = w
    c = contact(y, AIRBORNE, thrust_n=0.0, weight_n=WEIGHT)
    assert c.state is y and c.ground is AIRBORNE and c.event is ContactEvent.NONE


def test_touchdown_is_inelastic_and_level_keeping_yaw() -> None:
    y = state(0.01)
    c = contact(y, AIRBORNE, thrust_n=0.0, weight_n=WEIGHT)
    assert c.event is ContactEvent.TOUCHDOWN and c.ground.on_ground
    assert c.impact_speed_m_s == math.sqrt(1.0 + 4.0 + 9.0)
    assert c.state[Quadrotor.POS] == [2.0, -3.0, 0.0]
    assert c.state[Quadrotor.VEL] == [0.0, 0.0, 0.0]
    assert c.state[Quadrotor.OMEGA] == [0.0, 0.0, 0.0]
    assert c.state[Quadrotor.ROTORS] == ROTORS
    roll, pitch, yaw = np.degrees(quat.to_euler_zyx(c.state[Quadrotor.Q]))
    assert abs(roll) < 1e-12 and abs(pitch) < 1e-12
    assert math.isclose(yaw, np.degrees(quat.to_euler_zyx(y[Quadrotor.Q])[2]), abs_tol=1e-9)
    assert len(c.state) == Quadrotor.SIZE


def test_rest_attitude_level_with_heading_upside_down_and_unit() -> None:
    for euler in [(0.0, 0.0, -170.0), (179.0, 10.0, 30.0), (-60.0, 80.0, 100.0)]:
        q = quat.level_with_heading(quat.from_euler_deg(euler))
        assert q[1] == q[2] == 0.0 and q[0] >= 0.0
        assert math.isclose(quat.norm(q), 1.0)
        yaw = math.degrees(quat.to_euler_zyx(q)[2])
        expected = math.degrees(quat.to_euler_zyx(quat.from_euler_deg(euler))[2])
        assert math.isclose(yaw, expected, abs_tol=1e-9)


def test_held_on_the_ground_while_thrust_is_at_most_the_weight() -> None:
    ground = Ground(rest_pose(state(0.2)))
    moved = state(0.05, euler_deg=(3.0, 2.0, 50.0))
    moved[Quadrotor.ROTORS] = [100.0, 110.0, 120.0, 130.0]
    for thrust in (0.0, WEIGHT):
        c = contact(moved, ground, thrust_n=thrust, weight_n=WEIGHT)
        assert c.event is ContactEvent.NONE and c.ground is ground
        assert tuple(c.state[:13]) == ground.rest
        assert c.state[Quadrotor.ROTORS] == [100.0, 110.0, 120.0, 130.0]  # still spinning
    # Thrust above the weight but the period ended below the plane: still held.
    c = contact(moved, ground, thrust_n=1.1 * WEIGHT, weight_n=WEIGHT)
    assert c.event is ContactEvent.NONE and c.ground.on_ground


def test_lift_off_when_thrust_exceeds_the_weight() -> None:
    ground = Ground(rest_pose(state(0.2)))
    climbing = state(-0.001, v=(0.0, 0.0, -0.1))
    c = contact(climbing, ground, thrust_n=1.2 * WEIGHT, weight_n=WEIGHT)
    assert c.event is ContactEvent.LIFTOFF and not c.ground.on_ground
    assert c.state == climbing


def test_plant_falls_lands_and_rests_with_rotors_stopped() -> None:
    plant = Plant(VEHICLE, altitude_m=1.0, init_euler_deg=(5.0, 0.0, 30.0), noise=False)
    ground, events, speed = AIRBORNE, [], 0.0
    for _ in range(120):
        plant.advance((0.0, 0.0, 0.0, 0.0))
        c = contact(plant.state, ground, thrust_n=plant.rotor_wrench()[3], weight_n=WEIGHT)
        plant.state, ground = c.state, c.ground
        if c.event is not ContactEvent.NONE:
            events.append(c.event)
            speed = c.impact_speed_m_s
    assert events == [ContactEvent.TOUCHDOWN]
    assert abs(speed - math.sqrt(2.0 * 9.81)) < 0.3
    assert plant.position_m[2] == 0.0 and plant.velocity_m_s == (0.0, 0.0, 0.0)
    assert max(plant.rotor_speeds_rad_s) < 1.0
    assert math.isclose(math.degrees(quat.to_euler_zyx(plant.q)[2]), 30.0, abs_tol=0.5)


def test_plant_apply_ground_is_contact_through_touchdown_rest_and_lift_off() -> None:
    """``Plant.apply_ground`` (its airborne shortcut included) against ``contact`` itself."""
    plant = Plant(VEHICLE, altitude_m=1.0, init_euler_deg=(5.0, 0.0, 30.0), noise=False)
    twin = Plant(VEHICLE, altitude_m=1.0, init_euler_deg=(5.0, 0.0, 30.0), noise=False)
    ground, events = AIRBORNE, []
    full = VEHICLE.geometry.speeds_from_commands((1.0, 1.0, 1.0, 1.0))
    for k in range(200):
        speeds = (0.0, 0.0, 0.0, 0.0) if k < 120 else full  # fall and rest, then full thrust
        plant.advance(speeds)
        twin.advance(speeds)
        c = plant.apply_ground()
        assert c is not None
        expected = contact(twin.state, ground, thrust_n=twin.rotor_wrench()[3], weight_n=WEIGHT)
        twin.state, ground = expected.state, expected.ground
        assert (c.event, plant.state, plant.ground) == (expected.event, twin.state, ground), k
        if c.event is not ContactEvent.NONE:
            events.append(c.event)
    assert events == [ContactEvent.TOUCHDOWN, ContactEvent.LIFTOFF]
    assert plant.position_m[2] < -0.1 and not plant.ground.on_ground  # climbing away
