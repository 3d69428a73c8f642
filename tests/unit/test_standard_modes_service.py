"""The standard modes protocol and the component metadata through the command service."""

from __future__ import annotations

import json

from vehicle_core import make_core

from autopilot.modes import FlightMode
from autopilot.services import Services
from autopilot.services.effects import Broadcast, Reply, Text
from mavlink_dialect import mavlink as M


def command(services: Services, cmd: int, *params: float) -> list[object]:
    p = [*params, *[0.0] * (7 - len(params))]
    msg = M.MAVLink_command_long_message(1, 1, cmd, 0, *p)
    msg._header.srcSystem, msg._header.srcComponent = 255, 190
    return services.handle(msg)


def replies(effects: list[object]) -> list[object]:
    return [e.msg for e in effects if isinstance(e, Reply | Broadcast)]


def test_available_modes_are_sent_after_the_ack_and_a_bad_index_is_denied() -> None:
    services = Services(make_core(), persistent_params=False)
    out = replies(command(services, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES,
                          0))
    assert out[0].get_type() == "COMMAND_ACK" and out[0].result == M.MAV_RESULT_ACCEPTED
    assert [m.get_type() for m in out[1:]] == ["AVAILABLE_MODES"] * len(FlightMode)
    effects = command(services, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 99)
    assert replies(effects)[0].result == M.MAV_RESULT_DENIED
    assert any(isinstance(e, Text) and "AVAILABLE_MODES" in e.text for e in effects)


def test_set_standard_mode_altitude_hold_and_current_mode_follows() -> None:
    core = make_core()
    services = Services(core, persistent_params=False)
    effects = command(services, M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_MISSION)
    assert replies(effects)[-1].result == M.MAV_RESULT_FAILED and core.mode is FlightMode.STABILIZED
    [current] = [m for m in replies(command(services, M.MAV_CMD_REQUEST_MESSAGE,
                                            M.MAVLINK_MSG_ID_CURRENT_MODE))
                 if m.get_type() == "CURRENT_MODE"]
    assert current.custom_mode == FlightMode.STABILIZED.custom_mode
    effects = command(services, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)
    sent = replies(effects)
    assert core.mode is FlightMode.HOLD
    [change] = [m for m in sent if m.get_type() == "CURRENT_MODE"]  # broadcast on the change
    assert change.custom_mode == FlightMode.HOLD.custom_mode
    assert change.intended_custom_mode == FlightMode.HOLD.custom_mode


def test_component_metadata_points_at_the_files_the_ftp_server_has() -> None:
    services = Services(make_core(), persistent_params=False)
    for msg_id, field in ((M.MAVLINK_MSG_ID_COMPONENT_METADATA, "uri"),
                          (M.MAVLINK_MSG_ID_COMPONENT_INFORMATION, "general_metadata_uri")):
        ack, meta = replies(command(services, M.MAV_CMD_REQUEST_MESSAGE, msg_id))
        assert ack.result == M.MAV_RESULT_ACCEPTED
        path = getattr(meta, field).removeprefix("mftp://")
        general = json.loads(services.ftp.files[path])
        assert general["metadataTypes"][0]["uri"] == "mftp:///parameters.json"


def test_a_reset_reports_the_mode_it_returns_to_and_forgets_the_intended_one() -> None:
    core = make_core()
    services = Services(core, persistent_params=False)
    command(services, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)
    assert core.mode is FlightMode.HOLD and core.modes.intended is FlightMode.HOLD
    core.state.sim_connected = True
    effects = command(services, M.MAV_CMD_BA_SIM_RESET, *[float("nan")] * 7)
    [change] = [m for m in replies(effects) if m.get_type() == "CURRENT_MODE"]
    assert change.custom_mode == FlightMode.STABILIZED.custom_mode
    assert change.intended_custom_mode == 0 and core.modes.intended is None


def test_a_refused_request_is_not_the_intended_mode() -> None:
    core = make_core()
    services = Services(core, persistent_params=False)
    command(services, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    assert core.mode is FlightMode.STABILIZED and core.modes.intended is None  # no setpoints
