"""ALTCTL, the thrust-ignore hold, stick loss, height telemetry and the reset, no sockets.

The vehicle's core (:class:`autopilot.core.FlightCore`) and its services, called directly
as the process would (a decoded message in, effects out; one control step per sample),
with baro heights put where the simulator session puts them (``state.baro_height_m``).
The reset's ACK flow runs through the real :class:`autopilot.app.Autopilot` wiring (not
started) with transports that keep what they are given.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from vehicle_core import KeptLink, from_gcs

from airframe.vehicle import load_vehicle
from autopilot import atmosphere
from autopilot import quaternion as quat
from autopilot.app import Autopilot, AutopilotConfig
from autopilot.clock import SampleClock
from autopilot.core import RESET_TIMEOUT_US, FlightCore
from autopilot.land_detector import IN_AIR
from autopilot.manual import Sticks
from autopilot.modes import RC_LOSS_LAND_DELAY_S, FlightMode
from autopilot.params import ParamStore
from autopilot.services import Services
from autopilot.services.effects import Reply, Text, ToSim
from autopilot.state import Sample
from autopilot.streams import LinkKind, StreamTable
from autopilot.telemetry_source import build
from mavlink_dialect import mavlink as M
from mavlink_dialect.constants import HOME_ALT_MM, SIM_COMPONENT_ID
from mavlink_dialect.links import encode_frame, make_codec

PERIOD_US = 13_158
CENTRED = Sticks(0.0, 0.0, 0.5, 0.0)
RESET = M.MAV_CMD_BA_SIM_RESET


@pytest.fixture
def core() -> FlightCore:
    """The paper's vehicle with its own hover thrust (the estimator's thrust model agrees)."""
    vehicle = load_vehicle()
    clock = SampleClock()
    clock.set_us(1_000_000)
    return FlightCore(vehicle, ParamStore.for_airframe(vehicle), clock, system_id=1,
                      component_id=1, lockstep=True)


@pytest.fixture
def services(core: FlightCore) -> Services:
    return Services(core, persistent_params=False)


def fly(core: FlightCore, seconds: float, *, height: float | None = 10.0,
        q: quat.Quat = quat.IDENTITY, sticks: Sticks | None = None) -> list[str]:
    """Steps at the control rate: a sample (and a baro height) each, sticks if given."""
    texts = []
    for _ in range(round(seconds * 1e6 / PERIOD_US)):
        now = core.now_us + PERIOD_US
        core.clock.set_us(now)  # type: ignore[attr-defined]
        st = core.state
        st.sample = Sample(q, (0.0, 0.0, 0.0), now, now)
        st.sim_connected = True
        if height is not None:
            st.baro_height_m = height
        if sticks is not None:
            st.sticks, st.sticks_us = sticks, now
        _, text = core.step()
        if text:
            texts.append(text)
    return texts


def command(services: Services, cmd: int, *params: float) -> tuple[int | None, list[Any]]:
    p = [*params, *[0.0] * 7][:7]
    effects = services.handle(from_gcs(M.MAVLink_command_long_message(1, 1, cmd, 0, *p)))
    acks = [e.msg for e in effects if isinstance(e, Reply)
            and e.msg.get_type() == "COMMAND_ACK" and e.msg.command == cmd]
    return (acks[0].result if acks else None), effects


def set_mode(services: Services, main: int) -> tuple[int | None, list[Any]]:
    return command(services, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main)


def texts_of(effects: list[Any]) -> list[str]:
    return [e.text for e in effects if isinstance(e, Text)]


def arm(services: Services) -> None:
    assert command(services, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)[0] == M.MAV_RESULT_ACCEPTED


def target(services: Services, q: quat.Quat, thrust: float, mask: int) -> list[Any]:
    return services.handle(from_gcs(M.MAVLink_set_attitude_target_message(
        0, 1, 1, mask, list(q), 0.0, 0.0, 0.0, thrust)))


# ----------------------------------------------------------------------------- no baro
def test_without_baro_altctl_and_thrust_ignore_are_refused_with_a_reason(
        core: FlightCore, services: Services) -> None:
    fly(core, 0.5, height=None)
    result, effects = set_mode(services, 2)
    assert result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert any("height estimate" in t for t in texts_of(effects)), texts_of(effects)
    assert core.mode is FlightMode.STABILIZED
    effects = target(services, quat.IDENTITY, 0.5, 7 | 64)
    assert any("rejected" in t and "height" in t for t in texts_of(effects))
    assert core.state.last_setpoint_us is None  # no stream: OFFBOARD stays out of reach
    assert build(core, M.MAVLINK_MSG_ID_ALTITUDE) is None
    assert build(core, M.MAVLINK_MSG_ID_VFR_HUD) is None
    # STABILIZED flies as before: the hover thrust, no vertical controller.
    fly(core, 0.1, height=None)
    assert core.state.thrust == pytest.approx(core.hover_thrust)
    assert not core.state.vertical_active


# ----------------------------------------------------------------------------- ALTCTL
def test_altctl_climbs_on_the_stick_and_holds_at_centre(core: FlightCore,
                                                        services: Services) -> None:
    fly(core, 0.2)
    assert set_mode(services, 2)[0] == M.MAV_RESULT_ACCEPTED
    assert core.mode is FlightMode.ALTCTL
    fly(core, 0.2, sticks=CENTRED)
    arm(services)
    fly(core, 0.5, sticks=CENTRED)
    st = core.state
    assert st.vertical_active and st.vertical.height_sp_m == pytest.approx(10.0, abs=0.01)
    assert st.thrust == pytest.approx(core.hover_thrust, abs=0.01)
    fly(core, 0.05, sticks=Sticks(0.0, 0.0, 1.0, 0.0))  # full up: climb at MPC_Z_VEL_MAX_UP
    assert st.vertical.height_sp_m is None
    assert st.thrust > core.hover_thrust + 0.1
    fly(core, 0.5, height=9.0, sticks=CENTRED)  # centred below the lock: climbs back
    assert st.vertical.height_sp_m is not None


def test_altctl_without_sticks_holds_level_and_height(core: FlightCore,
                                                      services: Services) -> None:
    fly(core, 0.2)
    assert set_mode(services, 2)[0] == M.MAV_RESULT_ACCEPTED
    arm(services)
    fly(core, 1.0, height=10.0)
    assert core.state.q_ref == core.modes.hold_q
    assert core.state.vertical.height_sp_m == pytest.approx(10.0, abs=0.01)


def test_altctl_on_the_ground_idles_until_the_stick_asks_for_a_climb(
        core: FlightCore, services: Services) -> None:
    fly(core, 1.5, height=0.0)  # disarmed and still on the home ground: landed
    assert core.state.land.state == M.MAV_LANDED_STATE_ON_GROUND
    assert set_mode(services, 2)[0] == M.MAV_RESULT_ACCEPTED
    fly(core, 0.1, height=0.0, sticks=CENTRED)
    arm(services)
    fly(core, 2.0, height=0.0, sticks=CENTRED)
    st = core.state
    assert st.thrust == pytest.approx(float(core.params.value("MPC_THR_MIN")))
    assert st.land.state == M.MAV_LANDED_STATE_ON_GROUND and st.armed
    fly(core, 0.1, height=0.0, sticks=Sticks(0.0, 0.0, 0.9, 0.0))
    assert st.vertical_active and st.thrust > core.hover_thrust


def test_hold_holds_the_height_with_an_estimate(core: FlightCore, services: Services) -> None:
    fly(core, 0.2)
    assert command(services, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4,
                   3)[0] == M.MAV_RESULT_ACCEPTED
    arm(services)
    fly(core, 0.5)
    assert core.mode is FlightMode.HOLD and core.state.vertical_active
    assert core.state.vertical.height_sp_m == pytest.approx(10.0, abs=0.01)
    fly(core, 1.5, height=None)  # the baro stops: the hover thrust, as STABILIZED
    assert not core.state.vertical_active
    assert core.state.thrust == pytest.approx(core.hover_thrust)


def test_altctl_falls_back_to_stabilized_when_the_baro_stops(core: FlightCore,
                                                             services: Services) -> None:
    fly(core, 0.2)
    assert set_mode(services, 2)[0] == M.MAV_RESULT_ACCEPTED
    texts = fly(core, 1.2, height=None)
    assert core.mode is FlightMode.STABILIZED
    assert any("height estimate lost" in t for t in texts), texts


def test_stabilized_sticks_are_direct_thrust_and_attitude(core: FlightCore,
                                                          services: Services) -> None:
    fly(core, 0.2)
    arm(services)
    fly(core, 0.1, sticks=Sticks(0.0, 0.5, 0.75, 0.0))
    st = core.state
    assert not st.vertical_active and st.thrust > core.hover_thrust
    roll = quat.euler_zyx(st.q_ref)[0]
    tilt_max = float(core.params.value("MPC_MAN_TILT_MAX"))
    assert math.degrees(roll) == pytest.approx(0.5 * tilt_max, abs=0.1)


# ----------------------------------------------------------------------------- stick loss
def test_stick_loss_levels_holds_then_descends_and_regains(core: FlightCore,
                                                           services: Services) -> None:
    fly(core, 0.2)
    assert set_mode(services, 2)[0] == M.MAV_RESULT_ACCEPTED
    fly(core, 0.1, sticks=CENTRED)
    arm(services)
    right = Sticks(0.0, 0.5, 0.5, 0.2)
    fly(core, 1.0, sticks=right)
    assert core.modes.yaw_sp_rad > 0.0  # r = 0.2 turned the heading
    loss_s = float(core.params.value("COM_RC_LOSS_T"))
    texts = fly(core, loss_s + 0.1)  # no sticks
    assert [t for t in texts if "manual control lost" in t], texts
    st = core.state
    assert st.q_ref == core.modes.hold_q  # level, the held heading
    yaw_lost = quat.euler_zyx(st.q_ref)[2]
    assert yaw_lost > 0.0
    fly(core, 1.0)
    assert quat.euler_zyx(st.q_ref)[2] == pytest.approx(yaw_lost, abs=1e-9)
    assert st.vertical_active and st.vertical.height_sp_m is not None
    fly(core, RC_LOSS_LAND_DELAY_S - 1.5)  # 4.6 s after the loss
    assert st.vertical.height_sp_m is not None  # still holding
    fly(core, 0.6)
    assert st.vertical.height_sp_m is None  # descending at MPC_LAND_SPEED
    texts = fly(core, 0.1, sticks=right)
    assert texts == ["manual control regained"], texts
    assert st.rc_lost_us is None


def test_stick_loss_descent_lands_and_disarms(core: FlightCore, services: Services) -> None:
    fly(core, 0.2)
    assert set_mode(services, 2)[0] == M.MAV_RESULT_ACCEPTED
    fly(core, 0.1, sticks=CENTRED)
    arm(services)
    fly(core, 0.5, sticks=CENTRED)
    fly(core, RC_LOSS_LAND_DELAY_S + 1.0)
    assert core.state.armed
    # On the ground: the baro stands still, the controller winds the thrust down.
    texts = fly(core, 10.0, height=0.0)
    assert not core.state.armed
    assert any("disarmed" in t for t in texts), texts


# ----------------------------------------------------------------------------- offboard
def test_offboard_thrust_ignore_holds_the_height_at_entry(core: FlightCore,
                                                          services: Services) -> None:
    fly(core, 0.2)
    core.modes.set_offboard_timeout_s(60.0)  # one setpoint keeps OFFBOARD (COM_OF_LOSS_T)
    q15 = quat.from_euler_deg((15.0, 0.0, 0.0))
    assert texts_of(target(services, q15, 0.9, 7 | 64)) == []
    assert set_mode(services, 6)[0] == M.MAV_RESULT_ACCEPTED
    arm(services)
    fly(core, 0.5, q=q15)
    st = core.state
    assert st.vertical_active and st.vertical_key == "offboard-hold"
    assert st.vertical.height_sp_m == pytest.approx(10.0, abs=1e-3)  # the height at entry
    assert st.q_ref == st.target.q
    # tilt-compensated: more than the hover thrust, not the setpoint's 0.9
    assert st.thrust == pytest.approx(core.hover_thrust / math.cos(math.radians(15.0)), abs=0.02)
    # a setpoint without the bit: its thrust again; with it again, a new lock
    target(services, q15, 0.4, 7)
    fly(core, 0.05, height=12.0, q=q15)
    assert not st.vertical_active and st.thrust == pytest.approx(0.4)
    target(services, q15, 0.4, 7 | 64)
    fly(core, 0.05, height=12.0, q=q15)
    assert st.vertical_active and st.vertical.height_sp_m > 10.05  # locked anew, higher


# ----------------------------------------------------------------------------- telemetry
def test_height_telemetry_from_the_estimate(core: FlightCore, services: Services) -> None:
    fly(core, 2.0, height=3.0)
    alt = build(core, M.MAVLINK_MSG_ID_ALTITUDE)
    assert alt.altitude_relative == pytest.approx(3.0, abs=1e-3)
    assert alt.altitude_local == pytest.approx(3.0, abs=1e-3)
    assert alt.altitude_amsl == pytest.approx(HOME_ALT_MM / 1000 + 3.0, abs=1e-3)
    assert math.isnan(alt.bottom_clearance) and math.isnan(alt.altitude_terrain)
    hud = build(core, M.MAVLINK_MSG_ID_VFR_HUD)
    assert hud.alt == pytest.approx(HOME_ALT_MM / 1000 + 3.0, abs=1e-3)
    assert not core.state.armed and core.state.thrust > 0.5
    assert hud.throttle == 0 and hud.groundspeed == 0.0  # disarmed: 0, as PX4
    ext = build(core, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
    assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND  # disarmed and still
    assert ext.vtol_state == M.MAV_VTOL_STATE_UNDEFINED
    # REQUEST_MESSAGE and SET_MESSAGE_INTERVAL work for them as for the others
    for msg_id in (M.MAVLINK_MSG_ID_ALTITUDE, M.MAVLINK_MSG_ID_VFR_HUD,
                   M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
        result, effects = command(services, M.MAV_CMD_REQUEST_MESSAGE, msg_id)
        assert result == M.MAV_RESULT_ACCEPTED
        assert any(isinstance(e, Reply) and e.msg.get_msgId() == msg_id for e in effects)
    table = StreamTable(LinkKind.NORMAL, loop_period_us=PERIOD_US)
    assert table.interval_us(M.MAVLINK_MSG_ID_ALTITUDE) == 1_000_000
    assert table.interval_us(M.MAVLINK_MSG_ID_VFR_HUD) == 250_000
    effects = services.handle(from_gcs(M.MAVLink_command_long_message(
        1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_VFR_HUD, 100_000,
        0, 0, 0, 0, 0)), table)
    assert effects[0].msg.result == M.MAV_RESULT_ACCEPTED
    assert table.interval_us(M.MAVLINK_MSG_ID_VFR_HUD) == 100_000
    onboard = StreamTable(LinkKind.ONBOARD, loop_period_us=PERIOD_US)
    assert onboard.interval_us(M.MAVLINK_MSG_ID_ALTITUDE) == 100_000
    assert not table.supports(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)


def test_in_air_once_flying(core: FlightCore, services: Services) -> None:
    fly(core, 1.5)  # held by the simulator at 10 m, disarmed and still: "landed" (as PX4)
    assert build(core, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE).landed_state == \
        M.MAV_LANDED_STATE_ON_GROUND
    assert set_mode(services, 2)[0] == M.MAV_RESULT_ACCEPTED
    arm(services)
    fly(core, 0.1)
    # not the idle of the home ground: 10 m up, the height hold flies at once
    assert core.state.vertical_active
    assert core.state.thrust == pytest.approx(core.hover_thrust, abs=0.02)
    fly(core, 4.0)
    assert build(core, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE).landed_state == IN_AIR


# ----------------------------------------------------------------------------- reset
def test_reset_is_refused_without_a_simulator_or_with_infinity(
        core: FlightCore, services: Services) -> None:
    result, effects = command(services, RESET, *[math.nan] * 7)
    assert result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert any("reset refused: no simulator" in t for t in texts_of(effects))
    fly(core, 0.1)
    result, effects = command(services, RESET, math.inf, 0.0, 0.0, *[math.nan] * 4)
    assert result == M.MAV_RESULT_DENIED and any("infinite" in t for t in texts_of(effects))
    assert core.pending_reset is None


def test_reset_clears_the_flight_and_forwards_to_the_simulator(
        core: FlightCore, services: Services) -> None:
    fly(core, 0.2)
    core.sim_system_id = 1
    target(services, quat.from_euler_deg((10.0, 0.0, 0.0)), 0.7, 7)
    assert set_mode(services, 6)[0] == M.MAV_RESULT_ACCEPTED
    arm(services)
    core.state.sticks, core.state.sticks_us = CENTRED, core.now_us
    fly(core, 0.3)
    result, effects = command(services, RESET, -28.0, 13.0, -23.0, *[math.nan] * 4)
    assert result is None  # no ACK yet: it comes with the new state's first sample
    (forward,) = [e.msg for e in effects if isinstance(e, ToSim)]
    assert forward.get_type() == "COMMAND_LONG" and forward.command == RESET
    assert (forward.target_system, forward.target_component) == (1, SIM_COMPONENT_ID)
    assert (forward.param1, forward.param2, forward.param3) == (-28.0, 13.0, -23.0)
    assert math.isnan(forward.param7)
    assert any(t.startswith("reset: ") for t in texts_of(effects))
    st = core.state
    assert not st.armed and core.mode is FlightMode.STABILIZED and st.commands == (0.0,) * 4
    assert st.last_setpoint_us is None and st.sticks is None and st.sticks_us is None
    assert not st.height.valid(core.now_us) and st.vertical.integral_m_s2 == 0.0
    result, effects = command(services, RESET, *[math.nan] * 7)
    assert result == M.MAV_RESULT_TEMPORARILY_REJECTED  # one at a time
    assert core.pending_reset is not None


SIM = make_codec(1, SIM_COMPONENT_ID)
HPA_10M = atmosphere.pressure_pa(HOME_ALT_MM / 1000 + 10.0) / 100.0


def from_sim(msg: Any) -> Any:
    return make_codec(1, 1).parse_buffer(encode_frame(SIM, msg))[0]


def sim_period(autopilot: Autopilot, t_us: int) -> None:
    """One period of the simulator: baro, truth, AHRS (as sitl serve sends them)."""
    sim = autopilot.sim
    sim.on_message(from_sim(M.MAVLink_hil_sensor_message(
        t_us, 0, 0, 0, 0, 0, 0, 0, 0, 0, HPA_10M, 0, 0, 15.0,
        M.HIL_SENSOR_UPDATED_ABS_PRESSURE, 0)))
    sim.on_message(from_sim(M.MAVLink_hil_state_quaternion_message(
        t_us, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0, 0, HOME_ALT_MM + 10_000, 0, 0, 0, 0, 0, 0,
        0, 0)))
    sim.on_message(from_sim(M.MAVLink_attitude_quaternion_message(
        t_us // 1000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4)))


def reset_acks(link: KeptLink) -> list[Any]:
    return [m for m in link.messages() if m.get_type() == "COMMAND_ACK" and m.command == RESET]


@pytest.mark.parametrize("outcome", ["accepted", "refused", "silent"])
def test_reset_acks_once_when_the_simulator_answers(outcome: str) -> None:
    autopilot = Autopilot(AutopilotConfig(vehicle=load_vehicle(), lockstep=True))
    gcs, sim_link = KeptLink("gcs"), KeptLink("sim")
    autopilot.ground.add(gcs, StreamTable(LinkKind.NORMAL, loop_period_us=PERIOD_US))
    autopilot.sim.link = sim_link  # type: ignore[assignment]
    autopilot.core.state.sim_connected = True
    t = 1_000_000
    for _ in range(3):
        t += PERIOD_US
        sim_period(autopilot, t)
    assert autopilot.core.state.height_valid
    assert autopilot.core.state.height.height_m == pytest.approx(10.0, abs=1e-3)
    effects = autopilot.services.handle(from_gcs(M.MAVLink_command_long_message(
        1, 1, RESET, 0, *[math.nan] * 7)))
    autopilot.apply(effects, gcs, None)
    forwarded = [m for m in make_codec(1, 25).parse_buffer(b"".join(sim_link.frames)) or ()
                 if m.get_type() == "COMMAND_LONG"]
    assert [m.command for m in forwarded] == [RESET]
    assert reset_acks(gcs) == []
    if outcome == "accepted":
        sim_link_ack = M.MAVLink_command_ack_message(RESET, M.MAV_RESULT_ACCEPTED, 0, 0, 1, 1)
        autopilot.sim.on_message(from_sim(sim_link_ack))
        assert reset_acks(gcs) == []  # not before the new state's first sample
        t += PERIOD_US
        sim_period(autopilot, t)
        expected = M.MAV_RESULT_ACCEPTED
    elif outcome == "refused":
        autopilot.sim.on_message(from_sim(M.MAVLink_command_ack_message(
            RESET, M.MAV_RESULT_DENIED, 0, 0, 1, 1)))
        expected = M.MAV_RESULT_DENIED
    else:
        for _ in range(round(RESET_TIMEOUT_US / PERIOD_US) + 2):
            t += PERIOD_US
            sim_period(autopilot, t)
        expected = M.MAV_RESULT_FAILED
    for _ in range(3):
        t += PERIOD_US
        sim_period(autopilot, t)
    acks = reset_acks(gcs)
    assert [a.result for a in acks] == [expected]
    assert (acks[0].target_system, acks[0].target_component) == (255, 190)
    assert autopilot.core.pending_reset is None


def test_a_reset_the_simulator_would_refuse_leaves_the_vehicle_armed(
        core: FlightCore, services: Services) -> None:
    fly(core, 0.5)
    arm(services)
    result, effects = command(services, RESET, 200.0, 0.0, 0.0, *[math.nan] * 4)
    assert result == M.MAV_RESULT_DENIED and core.state.armed
    assert any("roll 200 deg outside +-180 deg" in t for t in texts_of(effects))
    assert not [e for e in effects if isinstance(e, ToSim)]


def test_stale_sticks_neither_disarm_nor_trip_the_stick_loss_after_arming(
        core: FlightCore, services: Services) -> None:
    fly(core, 0.5, sticks=Sticks(0.0, 0.0, 0.05, 0.0))  # sticks on the ground, throttle low
    fly(core, 7.0)  # then none for 7 s, disarmed: no failsafe
    assert core.state.rc_lost_us is None
    arm(services)
    assert core.state.sticks is None  # stale sticks are forgotten at arming
    texts = fly(core, 1.0)
    assert core.state.armed and not [t for t in texts if "disarmed" in t or "lost" in t]


def test_a_failsafe_mode_change_is_sent_as_current_mode() -> None:
    autopilot = Autopilot(AutopilotConfig(vehicle=load_vehicle(), lockstep=True))
    gcs, sim_link = KeptLink("gcs"), KeptLink("sim")
    autopilot.ground.add(gcs, StreamTable(LinkKind.NORMAL, loop_period_us=PERIOD_US))
    autopilot.sim.link = sim_link  # type: ignore[assignment]
    autopilot.core.state.sim_connected = True
    t = 1_000_000
    sim_period(autopilot, t + PERIOD_US)
    core = autopilot.core
    core.state.last_setpoint_us = core.now_us  # a setpoint stream, then none
    assert core.modes.request(FlightMode.OFFBOARD, core.now_us, core.now_us, quat.IDENTITY,
                              height_valid=True).accepted
    for k in range(2, 2 + round(0.6e6 / PERIOD_US)):  # COM_OF_LOSS_T 0.5 s passes
        sim_period(autopilot, t + k * PERIOD_US)
    assert core.mode is FlightMode.STABILIZED
    changes = [m for m in gcs.messages() if m.get_type() == "CURRENT_MODE"
               and m.custom_mode == FlightMode.STABILIZED.custom_mode]
    # the change itself (the 0.5 Hz stream sent STABILIZED at the start, nothing intended)
    assert [m.intended_custom_mode for m in changes][-1] == FlightMode.OFFBOARD.custom_mode
