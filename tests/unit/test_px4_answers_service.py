"""What a PX4 user's client gets back (missions, parameter types, commands), no sockets.

Each message is encoded by a ground station and decoded by the vehicle
(:func:`vehicle_core.from_gcs`), routed by :class:`autopilot.services.Services`; the
effects are read as the process would send them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from vehicle_core import from_gcs, make_core

from autopilot.core import FlightCore
from autopilot.services import Services
from autopilot.services.commands import UNSUPPORTED_TEXTS
from autopilot.services.effects import Broadcast, Reply, Text
from autopilot.streams import LinkKind, StreamTable
from mavlink_dialect import mavlink as M
from mavlink_dialect.params_wire import ParamType, encode_wire, param_name, param_value

MISSION_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                 M.MAV_MISSION_TYPE_RALLY)


@pytest.fixture
def core() -> FlightCore:
    return make_core()


@pytest.fixture
def services(core: FlightCore) -> Services:
    return Services(core, persistent_params=False)


def replies(effects: list[Any]) -> list[Any]:
    return [e.msg for e in effects if isinstance(e, Reply)]


def texts(effects: list[Any]) -> list[str]:
    return [e.text for e in effects if isinstance(e, Text)]


# ------------------------------------------------------------------ missions
@pytest.mark.parametrize("mission_type", MISSION_TYPES)
def test_an_upload_is_unsupported_at_once_with_the_reason(services: Services,
                                                          mission_type: int) -> None:
    effects = services.handle(from_gcs(M.MAVLink_mission_count_message(1, 1, 3,
                                                                       mission_type)))
    (ack,) = replies(effects)
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_UNSUPPORTED
    assert ack.mission_type == mission_type
    assert (ack.target_system, ack.target_component) == (255, 190)
    (text,) = [e for e in effects if isinstance(e, Text)]
    assert text.to_sender and "upload refused" in text.text and "no missions" in text.text


@pytest.mark.parametrize("mission_type", MISSION_TYPES)
def test_count_zero_is_a_clear(services: Services, mission_type: int) -> None:
    effects = services.handle(from_gcs(M.MAVLink_mission_count_message(1, 1, 0,
                                                                       mission_type)))
    (ack,) = replies(effects)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == mission_type
    assert texts(effects) == []


def test_an_item_outside_a_transfer_is_an_error_as_px4s(services: Services) -> None:
    item_int = M.MAVLink_mission_item_int_message(
        1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
        0, 0, 0, 0, 473977420, 85455940, 10.0, M.MAV_MISSION_TYPE_MISSION)
    item = M.MAVLink_mission_item_message(
        1, 1, 4, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
        0, 0, 0, 0, 47.39, 8.54, 10.0, M.MAV_MISSION_TYPE_FENCE)
    for msg, mission_type in ((item_int, M.MAV_MISSION_TYPE_MISSION),
                              (item, M.MAV_MISSION_TYPE_FENCE)):
        effects = services.handle(from_gcs(msg))
        (ack,) = replies(effects)
        assert ack.type == M.MAV_MISSION_ERROR and ack.mission_type == mission_type
        assert len(texts(effects)) == 1 and "no upload in progress" in texts(effects)[0]


def test_set_current_is_answered_with_a_text_and_the_command_denied(services: Services
                                                                     ) -> None:
    effects = services.handle(from_gcs(M.MAVLink_mission_set_current_message(1, 1, 2)))
    assert replies(effects) == [] and len(texts(effects)) == 1
    assert "no missions" in texts(effects)[0] and "item 2" in texts(effects)[0]
    effects = services.handle(from_gcs(M.MAVLink_command_long_message(
        1, 1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 2, 0, 0, 0, 0, 0, 0)))
    (ack,) = replies(effects)
    assert ack.command == M.MAV_CMD_DO_SET_MISSION_CURRENT
    assert ack.result == M.MAV_RESULT_DENIED and "no missions" in texts(effects)[0]
    effects = services.handle(from_gcs(M.MAVLink_command_long_message(
        1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)))
    (ack,) = replies(effects)
    assert ack.command == M.MAV_CMD_MISSION_START and ack.result == M.MAV_RESULT_DENIED
    assert texts(effects) == ["mission start denied: no missions: attitude and altitude "
                              "modes only"]


def test_mission_messages_for_another_vehicle_are_ignored(services: Services) -> None:
    assert services.handle(from_gcs(M.MAVLink_mission_count_message(7, 1, 3, 0))) == []
    assert services.handle(from_gcs(M.MAVLink_mission_set_current_message(7, 1, 0))) == []


# ------------------------------------------------------------------ commands
def command_long(cmd: int, *p: float) -> Any:
    return from_gcs(M.MAVLink_command_long_message(1, 1, cmd, 0,
                                                   *(*p, *([0.0] * (7 - len(p))))))


def command_int(cmd: int) -> Any:
    return from_gcs(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL, cmd, 0, 0,
                                                  0, 0, 0, 0, 0, 0, 10.0))


@pytest.mark.parametrize("cmd, words", [
    (M.MAV_CMD_NAV_TAKEOFF, "arm in ALTCTL"), (M.MAV_CMD_NAV_LAND, "descend"),
    (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, "fly back"),
    (M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, "restart the autopilot process"),
    (M.MAV_CMD_DO_FLIGHTTERMINATION, "forced disarm"),
    (M.MAV_CMD_DO_MOTOR_TEST, "arm in STABILIZED"),
    (M.MAV_CMD_DO_SET_ACTUATOR, "attitude law")])
def test_first_tried_commands_say_why_and_what_instead(services: Services, cmd: int,
                                                       words: str) -> None:
    for msg in (command_long(cmd, 1.0), command_int(cmd)):
        effects = services.handle(msg)
        (ack,) = replies(effects)
        assert ack.command == cmd and ack.result == M.MAV_RESULT_UNSUPPORTED
        (text,) = [e for e in effects if isinstance(e, Text)]
        assert text.to_sender and words in text.text and "not supported" in text.text


def test_other_unknown_commands_stay_silent(services: Services) -> None:
    assert 31337 not in UNSUPPORTED_TEXTS
    effects = services.handle(command_long(31337))
    assert [type(e) for e in effects] == [Reply]
    assert effects[0].msg.result == M.MAV_RESULT_UNSUPPORTED


def test_a_message_interval_below_minus_one_is_denied_with_a_text(core: FlightCore) -> None:
    services = Services(core, persistent_params=False)
    table = StreamTable(LinkKind.NORMAL, loop_period_us=13_158)
    msg_id = M.MAVLINK_MSG_ID_SYS_STATUS
    before = table.interval_us(msg_id)
    effects = services.handle(command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -2), table)
    (ack,) = replies(effects)
    assert ack.result == M.MAV_RESULT_DENIED and table.interval_us(msg_id) == before
    assert len(texts(effects)) == 1 and "-2 us refused" in texts(effects)[0]
    effects = services.handle(command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1), table)
    assert replies(effects)[0].result == M.MAV_RESULT_ACCEPTED and texts(effects) == []
    assert table.interval_us(msg_id) == -1


# ------------------------------------------------------------------ parameters
def param_set(name: str, wire: float, kind: int) -> Any:
    return from_gcs(M.MAVLink_param_set_message(1, 1, name.encode(), wire, kind))


@pytest.mark.parametrize("name, wire, sent, sent_name", [
    ("SYS_FAILURE_EN", 1.0, M.MAV_PARAM_TYPE_REAL32, "REAL32"),  # pymavlink's default
    ("RC_MAP_YAW", 4.0, M.MAV_PARAM_TYPE_REAL32, "REAL32"),
    ("RC_MAP_YAW", encode_wire(4, ParamType.INT32), M.MAV_PARAM_TYPE_UINT8, "UINT8"),
    ("SIM_TWIST_X", encode_wire(1, ParamType.INT32), M.MAV_PARAM_TYPE_INT32, "INT32"),
    ("ATT_KAPPA", encode_wire(1, ParamType.INT32), M.MAV_PARAM_TYPE_INT32, "INT32"),
    ("MPC_Z_VEL_MAX_UP", 2.0, M.MAV_PARAM_TYPE_REAL64, "REAL64"),  # the longest text
    ("MPC_Z_VEL_MAX_DN", 1.0, 0, "type 0")])
def test_a_set_of_another_type_is_refused_and_changes_nothing(
        core: FlightCore, services: Services, name: str, wire: float, sent: int,
        sent_name: str) -> None:
    before = core.params.value(name)
    kind = core.params.definition(name).type  # type: ignore[union-attr]
    effects = services.handle(param_set(name, wire, sent))
    assert core.params.value(name) == before
    assert not any(isinstance(e, Broadcast) for e in effects)
    (echo,) = replies(effects)
    assert param_name(echo) == name and echo.param_type == kind
    assert param_value(echo) == pytest.approx(before)
    (text,) = texts(effects)
    assert text == f"{name} is {ParamType(kind).name}, not {sent_name}: refused"
    assert len(text) <= 50  # one STATUSTEXT: a plain pymavlink client reads it whole


def test_a_set_of_the_right_type_still_works(core: FlightCore, services: Services) -> None:
    effects = services.handle(param_set("RC_MAP_YAW", encode_wire(5, ParamType.INT32),
                                        M.MAV_PARAM_TYPE_INT32))
    assert [type(e) for e in effects] == [Broadcast] and core.params.value("RC_MAP_YAW") == 5
    effects = services.handle(param_set("SIM_TWIST_X", 0.001, M.MAV_PARAM_TYPE_REAL32))
    assert [type(e) for e in effects] == [Broadcast]
    assert core.params.value("SIM_TWIST_X") == pytest.approx(0.001)


@pytest.mark.parametrize("name, wire, kind", [
    ("SYS_FAILURE_EN", encode_wire(5, ParamType.INT32), M.MAV_PARAM_TYPE_INT32),
    ("ATT_KAPPA", float("nan"), M.MAV_PARAM_TYPE_REAL32),
    ("MPC_THR_HOVER", 1.5, M.MAV_PARAM_TYPE_REAL32)])
def test_a_refusal_names_the_parameter_once(services: Services, name: str, wire: float,
                                            kind: int) -> None:
    (text,) = texts(services.handle(param_set(name, wire, kind)))
    assert text.startswith(f"{name}: ") and text.count(name) == 1, text


def test_a_params_file_warning_names_the_parameter_once(core: FlightCore,
                                                        tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"SYS_FAILURE_EN": 5}))
    (warning,) = core.params.load(path)
    assert warning == f"{path}: SYS_FAILURE_EN = 5 ignored: 5 is outside [0, 1]"
