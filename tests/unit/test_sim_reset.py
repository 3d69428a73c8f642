"""MAV_CMD_BA_SIM_RESET in the simulator core (:meth:`sitl.sim_core.SimCore.command`), no sockets.

The core is flown by the attitude controller from its own ATTITUDE_QUATERNION messages,
as the autopilot would, with commands answering each sample (lockstep).
"""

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
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.disturbance import Disturbance
from sitl.reset import InitialState, reset_request
from sitl.sim_core import ServeConfig, SimCore

VEHICLE = load_vehicle()
PERIOD_US = 1e6 / VEHICLE.ahrs.rate_hz
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
NAN = math.nan
PAPER = (-28.0, 13.0, -23.0)


def reset_msg(*params: float, target: tuple[int, int] = (1, SIM_COMPONENT_ID),
              command: int = mavlink.MAV_CMD_BA_SIM_RESET) -> Any:
    p = [*params] + [NAN] * (7 - len(params))
    msg = mavlink.MAVLink_command_long_message(*target, command, 0, *p)
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=1, srcComponent=1)  # the autopilot
    return msg


def fly(core: SimCore, ctrl: AttitudeController, n: int, *, armed: bool = True) -> list[Any]:
    """``n`` periods under the controller; returns the messages of each period sent."""
    sent = []
    for _ in range(n):
        wire = core.messages()
        sent.append(wire)
        att = wire[-1]
        out = ctrl.step((att.q1, att.q2, att.q3, att.q4),
                        (att.rollspeed, att.pitchspeed, att.yawspeed), quat.IDENTITY,
                        VEHICLE.hover_thrust_n)
        core.actuator(mavlink.MAVLink_hil_actuator_controls_message(
            core.plant.t_us, [*out.motor_commands] + [0.0] * 12, ARMED if armed else 0, 1),
            lockstep=True)
        core.step()
    return sent


def controller() -> AttitudeController:
    return AttitudeController(BoundedLaw(Gains.paper()), VEHICLE.geometry)


def euler_deg(att: Any) -> tuple[float, ...]:
    return tuple(math.degrees(a) for a in quat.to_euler_zyx((att.q1, att.q2, att.q3, att.q4)))


def texts(messages: list[Any]) -> list[str]:
    """The STATUSTEXTs among ``messages``, chunks assembled."""
    assembler = StatusTextAssembler()
    out = []
    for m in messages:
        if m.get_type() == "STATUSTEXT" and (got := assembler.add(m)) is not None:
            out.append(got[1])
    return out


def ack_of(messages: list[Any]) -> Any:
    (ack,) = [m for m in messages if m.get_type() == "COMMAND_ACK"]
    assert ack.command == mavlink.MAV_CMD_BA_SIM_RESET
    assert (ack.target_system, ack.target_component) == (1, 1)
    return ack


def test_next_attitude_is_the_reset_attitude_and_time_goes_on() -> None:
    core = SimCore(VEHICLE, ServeConfig(seed=3))
    fly(core, controller(), 200)  # 2.6 s flown from level
    t_before = core.plant.t_us
    answer = core.command_long(reset_msg(*PAPER, 0.0, 0.0, 0.0, 10.0))
    assert ack_of(answer).result == mavlink.MAV_RESULT_ACCEPTED
    (text,) = texts(answer)
    assert text.startswith(f"sim: reset at t={core.plant.t_s:.3f} s to roll -28.0 pitch 13.0")
    hil, att = core.sample()
    assert hil.time_usec == round(t_before + PERIOD_US) and hil.time_usec > t_before
    assert att.time_boot_ms == hil.time_usec // 1000
    assert max(abs(a - b) for a, b in zip(euler_deg(att), PAPER, strict=True)) < 0.5
    assert hil.alt == 488_000 + 10_000 and (hil.vx, hil.vy, hil.vz) == (0, 0, 0)
    # lockstep: a command answering the old sample is stale
    stale = core.stale
    old = mavlink.MAVLink_hil_actuator_controls_message(t_before, [0.5] * 16, ARMED, 1)
    assert not core.actuator(old, lockstep=True) and core.stale == stale + 1


def test_a_flight_after_reset_repeats_a_flight_after_start() -> None:
    fresh = SimCore(VEHICLE, ServeConfig(seed=9, init_euler_deg=PAPER))
    fly(fresh, controller(), 7, armed=False)  # held 7 periods, then released
    ref = fly(fresh, controller(), 150)

    core = SimCore(VEHICLE, ServeConfig(seed=9))
    core.schedule.active.append(Disturbance(start_s=0.5, duration_s=5.0, torque_nm=(0.05, 0, 0)))
    fly(core, controller(), 120)  # some other flight, then the reset
    core.command_long(reset_msg(*PAPER, 0.0, 0.0, 0.0, 10.0))
    assert core.schedule.active == [] and core.command is None and core.hold.held
    fly(core, controller(), 3, armed=False)  # held a different time
    after = fly(core, controller(), 150)
    for a, b in zip(ref, after, strict=True):
        assert [m.get_type() for m in a] == [m.get_type() for m in b]
        sa, sb = a[-1], b[-1]  # AHRS: bit for bit
        assert (sa.q1, sa.q2, sa.q3, sa.q4, sa.rollspeed) == (sb.q1, sb.q2, sb.q3, sb.q4,
                                                                sb.rollspeed)
        assert a[1].attitude_quaternion == b[1].attitude_quaternion  # truth
        assert (a[1].alt, a[1].vz) == (b[1].alt, b[1].vz)
        assert a[0].abs_pressure == b[0].abs_pressure  # barometer
    assert after[-1][1].time_usec > ref[-1][1].time_usec  # shifted, later


def test_release_after_reset_is_announced() -> None:
    core = SimCore(VEHICLE, ServeConfig())
    fly(core, controller(), 10)
    core.command_long(reset_msg(0.0, 0.0, 0.0))
    core.actuator(mavlink.MAVLink_hil_actuator_controls_message(
        core.plant.t_us, [0.5] * 16, ARMED, 1), lockstep=True)
    assert texts(core.step()) == [f"sim: released at t={core.plant.t_s - 1 / 76:.3f} s"]


def test_nan_keeps_the_initial_state_in_force() -> None:
    core = SimCore(VEHICLE, ServeConfig(init_euler_deg=(5.0, 0.0, 0.0), altitude_m=30.0,
                                        noise=False))
    fly(core, controller(), 50)
    assert ack_of(core.command_long(reset_msg())).result == mavlink.MAV_RESULT_ACCEPTED
    assert euler_deg(core.sample()[1])[0] == pytest.approx(5.0, abs=1e-4)
    assert core.sample()[0].alt == 488_000 + 30_000
    core.command_long(reset_msg(NAN, 20.0, NAN, NAN, NAN, NAN, 5.0))
    fly(core, controller(), 50)
    core.command_long(reset_msg())  # repeats the last reset's state
    assert euler_deg(core.sample()[1])[:2] == pytest.approx((5.0, 20.0), abs=1e-4)
    assert core.sample()[0].alt == 488_000 + 5_000


@pytest.mark.parametrize(("params", "reason"), [
    ((math.inf,), "param1 is inf"),
    ((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -math.inf), "param7 is -inf"),
    ((181.0,), "roll 181 deg outside +-180 deg"),
    ((0.0, 90.5), "pitch 90.5 deg outside +-90 deg"),
    ((0.0, 0.0, -200.0), "yaw -200 deg outside +-180 deg"),
    ((0.0, 0.0, 0.0, 0.0, 2001.0), "pitch rate 2001 deg/s outside +-2000 deg/s"),
    ((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0), "height -1 m outside 0..10000 m"),
    ((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2e4), "height 20000 m outside 0..10000 m"),
])
def test_rejects_give_reasons(params: tuple[float, ...], reason: str) -> None:
    core = SimCore(VEHICLE, ServeConfig())
    fly(core, controller(), 5)
    k, q = core.plant.k, list(core.plant.q)
    answer = core.command_long(reset_msg(*params))
    assert ack_of(answer).result == mavlink.MAV_RESULT_DENIED
    (text,) = texts(answer)
    assert text.startswith("sim: reset rejected: " + reason)
    assert core.plant.k == k and list(core.plant.q) == q and not core.hold.held


def test_not_for_us_or_other_commands() -> None:
    core = SimCore(VEHICLE, ServeConfig(system_id=3))
    assert core.command_long(reset_msg(target=(1, SIM_COMPONENT_ID))) == []
    assert core.command_long(reset_msg(target=(3, 1))) == []
    (ack,) = core.command_long(reset_msg(target=(3, SIM_COMPONENT_ID), command=400))
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    (ack, *_) = core.command_long(reset_msg(target=(0, 0)))
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED


def test_reset_to_the_ground_rests_on_its_legs() -> None:
    core = SimCore(VEHICLE, ServeConfig(noise=False))
    core.command_long(reset_msg(20.0, 0.0, 30.0, 0.0, 0.0, 0.0, 0.0))
    hil, att = core.sample()
    assert core.plant.ground.on_ground and hil.alt == 488_000
    assert euler_deg(att) == pytest.approx((0.0, 0.0, 30.0), abs=1e-4)


def test_request_reading() -> None:
    cur = InitialState((1.0, 2.0, 3.0), (4.0, 5.0, 6.0), 7.0)
    assert reset_request([NAN] * 7, cur) == cur
    assert reset_request([0.0] * 6 + [NAN], cur) == InitialState(
        (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 7.0)
    assert reset_request([NAN] * 3, cur) == "7 params expected, got 3"
    assert "yaw rate" in str(reset_request([0.0] * 5 + [-2350.0, 1.0], cur))


def test_rate_bound_is_beyond_any_gyro_range() -> None:
    """Corollary 2 starts beyond the gyro's range, as ``--init-rates-deg-s`` may."""
    narrow = SimCore(VEHICLE, ServeConfig(rate_range_deg_s=(250.0, 250.0, 250.0)))
    ok = narrow.command_long(reset_msg(0.0, 0.0, 0.0, 400.0, -400.0, 300.0, 50.0))
    assert ack_of(ok).result == mavlink.MAV_RESULT_ACCEPTED
    assert ack_of(narrow.command_long(reset_msg(0.0, 0.0, 0.0, 2001.0))).result == \
        mavlink.MAV_RESULT_DENIED
