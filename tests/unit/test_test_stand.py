"""``sitl serve --test-stand`` and ``--model rigid-body`` in the simulator core, no sockets."""

from __future__ import annotations

import math
from typing import Any

import pytest

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from autopilot.controller import AttitudeController
from autopilot.law import BoundedLaw, Gains
from mavlink_dialect import mavlink
from mavlink_dialect.constants import SIM_COMPONENT_ID
from sitl.plant import Model, Plant
from sitl.sim_core import ConfigError, ServeConfig, SimCore

VEHICLE = load_vehicle()
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
ROLL_30 = quat.from_euler_deg((30.0, 0.0, 0.0))


def step(core: SimCore, motors: Any) -> list[Any]:
    core.actuator(mavlink.MAVLink_hil_actuator_controls_message(
        core.plant.t_us, [*motors] + [0.0] * 12, ARMED, 1), lockstep=True)
    return core.step()


def fly(core: SimCore, n: int, q_ref: Any = quat.IDENTITY, thrust_n: float | None = None
        ) -> tuple[list[Any], list[Any]]:
    """``n`` periods under the attitude controller; (HIL states, events)."""
    ctrl = AttitudeController(BoundedLaw(Gains.paper()), VEHICLE.geometry)
    states, events = [], []
    for _ in range(n):
        hil, att = core.sample()
        states.append(hil)
        out = ctrl.step((att.q1, att.q2, att.q3, att.q4),
                        (att.rollspeed, att.pitchspeed, att.yawspeed), q_ref,
                        VEHICLE.hover_thrust_n if thrust_n is None else thrust_n)
        events += step(core, out.motor_commands)
    return states, events


def angle_deg(q: Any, q_ref: Any) -> float:
    e = quat.multiply(quat.conjugate(q_ref), q)
    return math.degrees(2.0 * math.acos(min(1.0, abs(e[0]))))


def test_test_stand_holds_30_deg_roll_for_120_s_without_ground() -> None:
    """Issue 11's acceptance in the core: no ground contact, attitude within 1 deg."""
    core = SimCore(VEHICLE, ServeConfig(test_stand=True, altitude_m=2.0, seed=5))
    n = round(120.0 * VEHICLE.ahrs.rate_hz)
    # at half the hover thrust a free vehicle would meet the ground within 0.9 s
    states, events = fly(core, n, ROLL_30, thrust_n=0.5 * VEHICLE.hover_thrust_n)
    assert events == [] or all("released" in str(e.text) for e in events)
    settled = states[4 * 76:]  # the step response settles within 4 s (yaw last)
    assert max(angle_deg(h.attitude_quaternion, ROLL_30) for h in settled) < 1.0
    assert {(h.lat, h.lon, h.alt, h.vx, h.vy, h.vz) for h in states} == {
        (states[0].lat, states[0].lon, 488_000 + 2_000, 0, 0, 0)}
    last = states[-1]  # the accelerometer at rest: C(q) (-g e3), roll 30 deg
    assert last.zacc == pytest.approx(-1000.0 * math.cos(math.radians(30.0)), abs=15.0)
    assert last.yacc == pytest.approx(-1000.0 * math.sin(math.radians(30.0)), abs=15.0)
    assert not core.plant.ground.on_ground


def test_test_stand_turns_as_in_free_flight() -> None:
    """Same commands, same attitude and rotors, bit for bit; only the translation differs."""
    free = SimCore(VEHICLE, ServeConfig(init_euler_deg=(-28.0, 13.0, -23.0), hold=False))
    stand = SimCore(VEHICLE, ServeConfig(init_euler_deg=(-28.0, 13.0, -23.0), hold=False,
                                         test_stand=True))
    a, _ = fly(free, 200)
    b, _ = fly(stand, 200)
    assert [h.attitude_quaternion for h in a] == [h.attitude_quaternion for h in b]
    assert free.plant.rotor_speeds_rad_s == stand.plant.rotor_speeds_rad_s
    assert a[-1].alt != b[-1].alt == 488_000 + 10_000


def test_test_stand_reset_moves_the_stand() -> None:
    core = SimCore(VEHICLE, ServeConfig(test_stand=True, noise=False))
    fly(core, 20)
    msg = mavlink.MAVLink_command_long_message(1, SIM_COMPONENT_ID,
                                               mavlink.MAV_CMD_BA_SIM_RESET, 0, 10.0, 0.0, 0.0,
                                               0.0, 0.0, 0.0, 0.0)
    assert core.command_long(msg)[0].result == mavlink.MAV_RESULT_ACCEPTED
    states, _ = fly(core, 100, ROLL_30)
    assert {h.alt for h in states} == {488_000}  # height 0 on the stand: not on the ground
    assert not core.plant.ground.on_ground


def test_rigid_body_takes_the_rotor_torques_of_eq_42() -> None:
    core = SimCore(VEHICLE, ServeConfig(model=Model.RIGID_BODY, hold=False, noise=False))
    u = (0.5, 0.62, 0.5, 0.41)
    step(core, u)
    smax = VEHICLE.geometry.max_speed_rad_s
    torque = VEHICLE.geometry.mix(tuple((smax * c) ** 2 for c in u))[0:3]
    ref = Plant(VEHICLE, model=Model.RIGID_BODY, noise=False)
    ref.advance(torque)
    assert core.plant.omega_rad_s == ref.omega_rad_s
    assert core.plant.omega_rad_s[0] > 0.0  # rotor 2 (left) faster: roll right
    hil, _ = core.sample()
    assert (hil.alt, hil.vz, hil.zacc) == (488_000 + 10_000, 0, -1000)  # at rest, nearly level
    assert abs(hil.xacc) + abs(hil.yacc) <= 2


def test_rigid_body_is_stabilised_from_the_paper_start() -> None:
    core = SimCore(VEHICLE, ServeConfig(model=Model.RIGID_BODY, seed=2,
                                        init_euler_deg=(-28.0, 13.0, -23.0)))
    states, events = fly(core, 5 * 76)
    errors = [angle_deg(h.attitude_quaternion, quat.IDENTITY) for h in states]
    assert errors[0] > 30.0 and max(errors[-76:]) < 2.0
    assert core.plant.k == 5 * 76 and not core.plant.quadrotor
    assert {h.alt for h in states} == {488_000 + 10_000}


def test_disarmed_rigid_body_has_no_torque() -> None:
    core = SimCore(VEHICLE, ServeConfig(model=Model.RIGID_BODY, hold=False, noise=False,
                                        init_rates_deg_s=(10.0, 0.0, 0.0)))
    core.actuator(mavlink.MAVLink_hil_actuator_controls_message(
        0, [1.0, 0.0, 0.0, 0.0] + [0.0] * 12, 0, 1), lockstep=True)
    core.step()
    assert core.plant.omega_rad_s[1] == 0.0  # torque-free: no pitch from rotor 1


def test_test_stand_is_for_the_quadrotor() -> None:
    with pytest.raises(ConfigError, match="--test-stand"):
        ServeConfig(model=Model.RIGID_BODY, test_stand=True)
