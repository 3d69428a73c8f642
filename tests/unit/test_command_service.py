"""The command service called directly with decoded messages (no sockets)."""

from __future__ import annotations

import math
from typing import Any

import pytest
from vehicle_core import from_gcs, make_core, with_sample

from autopilot.core import FlightCore
from autopilot.modes import FlightMode, MainMode
from autopilot.services.commands import CommandService
from autopilot.services.effects import Reply, Text, ToSim
from autopilot.services.setpoints import set_attitude_target
from autopilot.streams import LinkKind, StreamTable
from mavlink_dialect import mavlink as M
from mavlink_dialect.constants import FORCE_ARM_DISARM_MAGIC


def command(cmd: int, *p: float, target: int = 1) -> Any:
    params = (*p, *([0.0] * (7 - len(p))))
    return from_gcs(M.MAVLink_command_long_message(target, 1, cmd, 0, *params))


def ack_of(effects: list[Any]) -> Any:
    acks = [e.msg for e in effects if isinstance(e, Reply) and e.msg.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1, effects
    return acks[0]


@pytest.fixture
def core() -> FlightCore:
    return make_core()


def test_arming_needs_an_ahrs_sample_and_a_simulator(core: FlightCore) -> None:
    effects = CommandService(core).handle(command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), None)
    assert isinstance(effects[0], Text) and "arming denied" in effects[0].text
    ack = ack_of(effects)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert not core.state.armed


def test_arm_captures_the_heading_then_disarm(core: FlightCore) -> None:
    yaw = math.radians(60.0)
    with_sample(core, (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)))
    service = CommandService(core)
    effects = service.handle(command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), None)
    assert ack_of(effects).result == M.MAV_RESULT_ACCEPTED and core.state.armed
    assert [e.text for e in effects if isinstance(e, Text)] == ["armed"]
    assert core.modes.hold_q == pytest.approx((math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)))
    effects = service.handle(command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0,
                                     FORCE_ARM_DISARM_MAGIC), None)
    assert ack_of(effects).result == M.MAV_RESULT_ACCEPTED and not core.state.armed
    assert [e.text for e in effects if isinstance(e, Text)] == ["disarmed (forced)"]


@pytest.mark.parametrize("param1, shown", [(2.0, "2.000"), (1.5, "1.500"), (-0.5, "-0.500"),
                                           (0.5, "0.500"), (0.3, "0.300"), (math.nan, "nan")])
def test_arm_with_another_value_is_denied_with_px4s_text(core: FlightCore, param1: float,
                                                          shown: str) -> None:
    with_sample(core)
    effects = CommandService(core).handle(command(M.MAV_CMD_COMPONENT_ARM_DISARM, param1),
                                          None)
    assert ack_of(effects).result == M.MAV_RESULT_DENIED and not core.state.armed
    assert [(e.severity, e.text) for e in effects if isinstance(e, Text)] == [
        (M.MAV_SEVERITY_CRITICAL, f"Unsupported ARM_DISARM param: {shown}")]


def test_a_stray_arm_disarm_value_does_not_disarm_in_flight(core: FlightCore) -> None:
    """PX4 rounds param1 (0.3 disarms); an in-air disarm stops the motors: only 0 does it."""
    with_sample(core)
    service = CommandService(core)
    assert ack_of(service.handle(command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), None)).result \
        == M.MAV_RESULT_ACCEPTED and core.state.armed
    for stray in (0.3, 0.49, -0.2):
        effects = service.handle(command(M.MAV_CMD_COMPONENT_ARM_DISARM, stray), None)
        assert ack_of(effects).result == M.MAV_RESULT_DENIED and core.state.armed
    # param2 is rounded as PX4's Commander rounds it: 21196.3 forces
    effects = service.handle(command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0,
                                     FORCE_ARM_DISARM_MAGIC + 0.3), None)
    assert ack_of(effects).result == M.MAV_RESULT_ACCEPTED and not core.state.armed
    assert [e.text for e in effects if isinstance(e, Text)] == ["disarmed (forced)"]


def test_unknown_command_is_unsupported_and_other_systems_are_ignored(core: FlightCore) -> None:
    service = CommandService(core)
    effects = service.handle(command(31337), None)
    assert [type(e) for e in effects] == [Reply]
    assert ack_of(effects).result == M.MAV_RESULT_UNSUPPORTED
    assert service.handle(command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=7), None) == []


def test_request_message_answers_after_the_ack(core: FlightCore) -> None:
    service = CommandService(core)
    effects = service.handle(command(M.MAV_CMD_REQUEST_MESSAGE,
                                     M.MAVLINK_MSG_ID_AUTOPILOT_VERSION), None)
    assert [e.msg.get_type() for e in effects] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert effects[0].msg.result == M.MAV_RESULT_ACCEPTED
    for msg_id in (M.MAVLINK_MSG_ID_ATTITUDE, 12345, 30.5, math.nan):  # no sample; unknown
        effects = service.handle(command(M.MAV_CMD_REQUEST_MESSAGE, msg_id), None)
        assert [e.msg.get_type() for e in effects] == ["COMMAND_ACK"]
        assert effects[0].msg.result == M.MAV_RESULT_UNSUPPORTED
    with_sample(core)
    effects = service.handle(command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_ATTITUDE),
                             None)
    assert [e.msg.get_type() for e in effects] == ["COMMAND_ACK", "ATTITUDE"]


def test_message_intervals_act_on_the_link_they_came_on(core: FlightCore) -> None:
    service = CommandService(core)
    table = StreamTable(LinkKind.NORMAL, loop_period_us=13_158)
    hb = M.MAVLINK_MSG_ID_SYS_STATUS
    effects = service.handle(command(M.MAV_CMD_SET_MESSAGE_INTERVAL, hb, 200_000), table)
    assert ack_of(effects).result == M.MAV_RESULT_ACCEPTED
    assert table.interval_us(hb) == 200_000
    effects = service.handle(command(M.MAV_CMD_GET_MESSAGE_INTERVAL, hb), table)
    assert [e.msg.get_type() for e in effects] == ["COMMAND_ACK", "MESSAGE_INTERVAL"]
    assert effects[1].msg.interval_us == 200_000
    for p1 in (70000.0, -1.0, 30.7):
        effects = service.handle(command(M.MAV_CMD_GET_MESSAGE_INTERVAL, p1), table)
        assert ack_of(effects).result == M.MAV_RESULT_DENIED
    effects = service.handle(command(M.MAV_CMD_SET_MESSAGE_INTERVAL, hb, 1000), None)
    assert ack_of(effects).result == M.MAV_RESULT_DENIED


def test_disturbance_command_goes_to_the_simulator(core: FlightCore) -> None:
    service = CommandService(core)
    cmd = command(M.MAV_CMD_BA_DISTURBANCE, 0.05, math.nan, -0.1, 0.0, 0.0, 0.0, 0.3)
    assert ack_of(service.handle(cmd, None)).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    core.state.sim_connected = True
    effects = service.handle(cmd, None)
    assert ack_of(effects).result == M.MAV_RESULT_ACCEPTED
    (to_sim,) = [e for e in effects if isinstance(e, ToSim)]
    assert list(to_sim.msg.torque_nm) == pytest.approx([0.05, 0.0, -0.1])  # NaN: 0
    assert to_sim.msg.duration_s == pytest.approx(0.3)
    for bad in ((math.inf, 0, 0, 0, 0, 0, 0.3), (0.1, 0, 0, 0, 0, 0, -1.0)):
        effects = service.handle(command(M.MAV_CMD_BA_DISTURBANCE, *bad), None)
        assert ack_of(effects).result == M.MAV_RESULT_DENIED
        assert not [e for e in effects if isinstance(e, ToSim)]


def test_offboard_needs_a_setpoint_stream(core: FlightCore) -> None:
    with_sample(core)
    service = CommandService(core)
    offboard = command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                       MainMode.OFFBOARD)
    effects = service.handle(offboard, None)
    assert ack_of(effects).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert any(isinstance(e, Text) and "OFFBOARD needs" in e.text for e in effects)
    assert core.mode is FlightMode.STABILIZED
    q = (0.9238795, 0.3826834, 0.0, 0.0)
    assert set_attitude_target(core, from_gcs(M.MAVLink_set_attitude_target_message(
        0, 1, 1, 0, q, 0.0, 0.0, 0.0, 0.6))) == []
    assert ack_of(service.handle(offboard, None)).result == M.MAV_RESULT_ACCEPTED
    assert core.mode is FlightMode.OFFBOARD


def test_command_int_carries_the_same_parameters(core: FlightCore) -> None:
    with_sample(core)
    msg = from_gcs(M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0,
                                                 1.0, 0, 0, 0, 0, 0, 0.0))
    assert ack_of(CommandService(core).handle(msg, None)).result == M.MAV_RESULT_ACCEPTED
    assert core.state.armed
