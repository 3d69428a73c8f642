"""ESC_STATUS and ESC_INFO from the simulator's rotor speeds, as a PX4 SITL streams them.

The dialect's two messages are upstream's field for field (CRC_EXTRA 251 and 10, as
upstream's generated C headers say); the autopilot keeps each whole rotor report
(NAMED_VALUE_FLOAT ``ROT1_RAD_S`` .. ``ROT4_RAD_S``) it gets from the simulator and streams
both at PX4's default rates, nothing before the first report.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import pytest
from vehicle_core import KeptLink, from_gcs, make_core

from airframe.vehicle import load_vehicle
from autopilot import telemetry_source
from autopilot.app import Autopilot, AutopilotConfig
from autopilot.services.commands import CommandService
from autopilot.state import ROTOR_NAMES, RotorSpeeds
from autopilot.streams import LinkKind, StreamTable, default_rates_hz
from autopilot.telemetry import esc_info, esc_status, rpm_of
from mavlink_dialect import mavlink as M
from mavlink_dialect.links import encode_frame, make_codec
from sitl import hil_messages

ESC_STATUS, ESC_INFO = M.MAVLINK_MSG_ID_ESC_STATUS, M.MAVLINK_MSG_ID_ESC_INFO
SPEEDS = (512.25, 0.0, 733.5, 1000.0)  # rad/s, rotors 1..4
RPM = [4892, 0, 7004, 9549]  # round(w * 60 / 2 pi)


def decoded(msg: Any) -> Any:
    """``msg`` framed by the autopilot's codec and parsed back with our dialect."""
    out = make_codec(255, 190).parse_buffer(encode_frame(make_codec(1, 1), msg))
    assert out is not None and len(out) == 1
    return out[0]


def report(rotors: RotorSpeeds, t_ms: int, speeds: tuple[float, ...], now_us: int) -> list[bool]:
    return [rotors.take(name, t_ms, w, now_us) for name, w in zip(ROTOR_NAMES, speeds,
                                                                   strict=True)]


def test_crc_extra_and_fields_are_upstreams() -> None:
    # upstream common.xml: ESC_INFO id 290, CRC_EXTRA 251, 46 bytes; ESC_STATUS 291, 10, 57
    info, status = M.MAVLink_esc_info_message, M.MAVLink_esc_status_message
    assert (info.id, info.crc_extra, info.unpacker.size) == (290, 251, 46)
    assert (status.id, status.crc_extra, status.unpacker.size) == (291, 10, 57)
    assert info.fieldnames == ["index", "time_usec", "counter", "count", "connection_type",
                               "info", "failure_flags", "error_count", "temperature"]
    assert status.fieldnames == ["index", "time_usec", "rpm", "voltage", "current"]
    assert M.ESC_CONNECTION_TYPE_PPM == 0 and M.ESC_CONNECTION_TYPE_DSHOT == 5
    assert M.ESC_FAILURE_OVER_CURRENT == 1 and M.ESC_FAILURE_GENERIC == 64


def test_rotor_names_are_the_simulators() -> None:
    assert ROTOR_NAMES == hil_messages.ROTOR_NAMES


def test_rpm_of() -> None:
    assert [rpm_of(w) for w in SPEEDS] == RPM
    assert rpm_of(2 * math.pi * 1000 / 60) == 1000
    assert rpm_of(-10.5) == -100  # reverse rotation is negative, as upstream says
    assert rpm_of(math.nan) == 0 and rpm_of(math.inf) == 0
    assert rpm_of(1e12) == 2**31 - 1


def test_a_report_is_kept_whole() -> None:
    rotors = RotorSpeeds()
    assert report(rotors, 40, SPEEDS[:3] + (1.0,), 39_000)[:3] == [False] * 3
    assert rotors.speeds_rad_s == (512.25, 0.0, 733.5, 1.0) and rotors.counter == 1
    assert (rotors.sim_time_ms, rotors.received_us) == (40, 39_000)
    # a newer report's name drops the incomplete one before it
    rotors.take("ROT1_RAD_S", 50, 9.0, 49_000)
    rotors.take("ROT2_RAD_S", 50, 9.0, 49_000)
    assert report(rotors, 60, SPEEDS, 59_000) == [False, False, False, True]
    assert rotors.speeds_rad_s == SPEEDS and rotors.counter == 2
    assert not rotors.take("BA_W", 70, 3.0, 69_000)  # not a rotor name: ignored
    assert rotors.speeds_rad_s == SPEEDS


def test_esc_status_and_info_fields() -> None:
    status = decoded(esc_status(1_234_567, SPEEDS))
    assert status.get_type() == "ESC_STATUS"
    assert (status.index, status.time_usec, status.rpm) == (0, 1_234_567, RPM)
    assert status.voltage == [0.0] * 4 and status.current == [0.0] * 4
    info = decoded(esc_info(1_234_567, 65_537))
    assert info.get_type() == "ESC_INFO"
    assert (info.index, info.time_usec, info.counter, info.count) == (0, 1_234_567, 1, 4)
    assert info.connection_type == M.ESC_CONNECTION_TYPE_PPM and info.info == 0b1111
    assert info.failure_flags == [0] * 4 and info.error_count == [0] * 4
    assert info.temperature == [2**15 - 1] * 4  # INT16_MAX: not supplied


def test_built_from_the_latest_rotor_speeds_while_fresh() -> None:
    core = make_core()  # autopilot time 1 s
    core.state.sim_connected = True
    assert telemetry_source.ROTORS == {ESC_STATUS, ESC_INFO}
    for msg_id in telemetry_source.ROTORS:
        assert telemetry_source.build(core, msg_id) is None  # no report yet
    report(core.state.rotors, 987, SPEEDS, core.now_us)
    report(core.state.rotors, 1000, SPEEDS, core.now_us)
    status = decoded(telemetry_source.build(core, ESC_STATUS))
    assert (status.index, status.time_usec, status.rpm) == (0, 1_000_000, RPM)
    info = decoded(telemetry_source.build(core, ESC_INFO))
    assert (info.counter, info.time_usec) == (2, 1_000_000)
    core.state.sim_connected = False  # the simulator gone: in lockstep time stops with it
    assert telemetry_source.build(core, ESC_STATUS) is None
    assert telemetry_source.build(core, ESC_INFO) is None
    core.state.sim_connected = True
    core.clock.set_us(1_000_000 + telemetry_source.ROTOR_TIMEOUT_US)
    assert telemetry_source.build(core, ESC_STATUS) is not None
    core.clock.set_us(1_000_001 + telemetry_source.ROTOR_TIMEOUT_US)  # stale: none
    assert telemetry_source.build(core, ESC_STATUS) is None
    assert telemetry_source.build(core, ESC_INFO) is None
    core.clock.reset()  # a new simulator's clock: the old report is not this clock's
    assert telemetry_source.build(core, ESC_STATUS) is None


def test_px4_default_rates() -> None:
    # PX4 mavlink_main.cpp streams_mode_normal / streams_mode_onboard
    assert {m: default_rates_hz("normal")[m] for m in (ESC_INFO, ESC_STATUS)} == \
        {ESC_INFO: 1.0, ESC_STATUS: 1.0}
    assert {m: default_rates_hz("onboard")[m] for m in (ESC_INFO, ESC_STATUS)} == \
        {ESC_INFO: 10.0, ESC_STATUS: 10.0}


def _frames(t_us: int, speeds: tuple[float, ...] | None) -> list[Any]:
    """One simulator period as the autopilot decodes it: rotor report (if any), sample."""
    codec = make_codec(1, 25)
    q = [1.0, 0.0, 0.0, 0.0]
    out = [] if speeds is None else list(hil_messages.rotor_speed_payloads(t_us, speeds))
    out += [M.MAVLink_hil_state_quaternion_message(t_us, q, 0, 0, 0, 473977420, 85455940,
                                                   498_000, 0, 0, 0, 0, 0, 0, 0, -1000),
            M.MAVLink_attitude_quaternion_message(t_us // 1000, *q, 0, 0, 0, [0] * 4)]
    return [make_codec(1, 1).parse_buffer(encode_frame(codec, m))[0] for m in out]


@pytest.mark.parametrize(("kind", "per_8s"), [(LinkKind.NORMAL, 8), (LinkKind.ONBOARD, 80)])
def test_streamed_from_the_simulator_report_on(kind: LinkKind, per_8s: int) -> None:
    """The simulator's NAMED_VALUE_FLOAT in, ESC_STATUS / ESC_INFO out, at the link's rates."""
    async def fly() -> tuple[list[Any], list[Any]]:
        ap = Autopilot(AutopilotConfig(vehicle=load_vehicle(), lockstep=True))
        loop_us = round(ap.period_s * 1e6)
        gcs = KeptLink("gcs")
        ap.ground.add(gcs, StreamTable(kind, loop_period_us=loop_us))
        ap.sim.link = KeptLink("sim")  # type: ignore[assignment]
        ap.core.state.sim_connected = True  # as the connection's callback sets it
        before: list[Any] = []
        for k in range(1, 1 + 2 * 76):  # 2 s without rotor reports: no ESC messages
            for m in _frames(k * loop_us, None):
                ap.sim.on_message(m)
        before = gcs.messages()
        gcs.frames.clear()
        for k in range(1 + 2 * 76, 1 + 10 * 76):  # then 8 s with them, every 8 periods
            speeds = (500.0 + k, 510.0, 520.0, 530.0) if k % 8 == 0 else None
            for m in _frames(k * loop_us, speeds):
                ap.sim.on_message(m)
        return before, gcs.messages()

    before, after = asyncio.run(fly())
    assert not [m for m in before if m.get_type().startswith("ESC_")]
    statuses = [m for m in after if m.get_type() == "ESC_STATUS"]
    infos = [m for m in after if m.get_type() == "ESC_INFO"]
    assert per_8s - 2 <= len(statuses) <= per_8s + 1
    assert per_8s - 2 <= len(infos) <= per_8s + 1
    latest: dict[str, float] = {}  # the rotor speeds heard so far, by name
    checked = 0
    for m in after:
        if m.get_type() == "NAMED_VALUE_FLOAT" and m.name in ROTOR_NAMES:
            latest[m.name] = m.value
        elif m.get_type() == "ESC_STATUS":  # the last whole report before it
            assert m.rpm == [rpm_of(latest[name]) for name in ROTOR_NAMES]
            assert m.rpm[1:] == [4870, 4966, 5061] and m.index == 0
            checked += 1
    assert checked == len(statuses)
    reports = sum(1 for k in range(1 + 2 * 76, 1 + 10 * 76) if k % 8 == 0)
    assert [m.counter for m in infos] == sorted(m.counter for m in infos)
    # each ESC_INFO counts the reports so far: the last one at most a send interval old
    assert reports - math.ceil(76 / per_8s) - 1 <= infos[-1].counter <= reports


def test_request_message_and_message_interval_of_the_esc_messages() -> None:
    core = make_core()
    core.state.sim_connected = True
    service = CommandService(core)

    def request(msg_id: int) -> list[Any]:
        return service.handle(from_gcs(M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0)), None)

    for msg_id in (ESC_STATUS, ESC_INFO):  # no rotor report yet: UNSUPPORTED, as HEIGHT's
        effects = request(msg_id)
        assert [e.msg.get_type() for e in effects] == ["COMMAND_ACK"]
        assert effects[0].msg.result == M.MAV_RESULT_UNSUPPORTED
    report(core.state.rotors, 1000, SPEEDS, core.now_us)
    effects = request(ESC_STATUS)
    assert [e.msg.get_type() for e in effects] == ["COMMAND_ACK", "ESC_STATUS"]
    assert effects[0].msg.result == M.MAV_RESULT_ACCEPTED and effects[1].msg.rpm == RPM
    table = StreamTable(LinkKind.ONBOARD, loop_period_us=13_158)
    assert table.interval_us(ESC_STATUS) == 100_000
    effects = service.handle(from_gcs(M.MAVLink_command_long_message(
        1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ESC_STATUS, 500_000, 0, 0, 0, 0, 0)), table)
    assert effects[0].msg.result == M.MAV_RESULT_ACCEPTED
    assert table.interval_us(ESC_STATUS) == 500_000
