"""SYS_STATUS's pre-arm and barometer bits, and VFR_HUD's throttle, as PX4 sends them.

MAVSDK's ``telemetry.health().is_armable`` is SYS_STATUS's MAV_SYS_STATUS_PREARM_CHECK
health bit: it must say what an arming command would get now (autopilot.prearm).
"""

from __future__ import annotations

import pytest
from vehicle_core import from_gcs, make_core, with_sample

from autopilot import telemetry as tm
from autopilot.altitude import HeightEstimate
from autopilot.core import FlightCore
from autopilot.manual import Sticks
from autopilot.prearm import NO_AHRS, prearm_refusal
from autopilot.services import Services
from autopilot.services.effects import Reply, Text
from autopilot.streams import LinkKind, StreamTable
from autopilot.telemetry_source import build
from mavlink_dialect import mavlink as M

pytestmark = pytest.mark.unit

PREARM = M.MAV_SYS_STATUS_PREARM_CHECK
BARO = M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE


def _status(core: FlightCore) -> tuple[bool, bool, bool | None]:
    """(pre-arm present, pre-arm healthy, barometer healthy or None when absent)."""
    m = build(core, M.MAVLINK_MSG_ID_SYS_STATUS)
    assert m.onboard_control_sensors_enabled == m.onboard_control_sensors_present
    baro = bool(m.onboard_control_sensors_health & BARO) \
        if m.onboard_control_sensors_present & BARO else None
    return (bool(m.onboard_control_sensors_present & PREARM),
            bool(m.onboard_control_sensors_health & PREARM), baro)


def _arm(core: FlightCore) -> tuple[int, list[str]]:
    """An unforced arming through the command service: its result and its texts."""
    services = Services(core, persistent_params=False)
    streams = StreamTable(LinkKind.NORMAL, loop_period_us=13158)
    effects = services.handle(from_gcs(M.MAVLink_command_long_message(
        1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)), streams)
    acks = [e.msg for e in effects if isinstance(e, Reply) and e.msg.get_type() == "COMMAND_ACK"]
    return acks[0].result, [e.text for e in effects if isinstance(e, Text)]


def test_the_prearm_bit_says_what_an_arming_would_get() -> None:
    core = make_core()
    assert _status(core)[:2] == (True, False)  # no sample: present, not healthy
    assert prearm_refusal(core) == NO_AHRS
    assert _arm(core) == (M.MAV_RESULT_TEMPORARILY_REJECTED, [NO_AHRS])
    with_sample(core)
    assert _status(core)[:2] == (True, True) and prearm_refusal(core) is None
    core.state.sticks, core.state.sticks_us = Sticks(0.0, 0.0, 0.9, 0.0), core.now_us
    assert _status(core)[:2] == (True, False)  # STABILIZED, throttle high: it would refuse
    result, texts = _arm(core)
    assert result == M.MAV_RESULT_TEMPORARILY_REJECTED and texts == [prearm_refusal(core)]
    core.state.sticks = Sticks(0.0, 0.0, 0.0, 0.0)
    assert _status(core)[:2] == (True, True)
    assert _arm(core)[0] == M.MAV_RESULT_ACCEPTED and core.state.armed
    core.state.sticks = Sticks(0.0, 0.0, 0.9, 0.0)
    assert _status(core)[:2] == (True, True)  # armed: healthy (nothing to refuse)
    core.state.fault_watchdog = True
    assert prearm_refusal(core) == NO_AHRS


def test_the_barometer_bit_is_absent_until_a_sample_then_follows_the_estimate() -> None:
    core = make_core()
    with_sample(core)
    assert _status(core)[2] is None
    core.state.baro_time_us = core.now_us
    assert _status(core)[2] is False  # a sample, but no height estimate from it yet
    core.state.height = HeightEstimate(last_baro_us=core.now_us)
    assert core.state.height.valid(core.now_us) and _status(core)[2] is True


def test_sys_status_bits_directly() -> None:
    m = tm.sys_status(load=0.1, ahrs_healthy=True)
    assert m.onboard_control_sensors_present & PREARM and not m.onboard_control_sensors_health \
        & PREARM and not m.onboard_control_sensors_present & BARO
    m = tm.sys_status(load=0.1, ahrs_healthy=True, prearm_ok=True, baro=True)
    assert m.onboard_control_sensors_health & PREARM and m.onboard_control_sensors_health & BARO


def test_vfr_hud_throttle_is_zero_while_disarmed() -> None:
    core = make_core()
    with_sample(core)
    core.state.height = HeightEstimate(last_baro_us=core.now_us)
    core.state.thrust = 0.58
    assert build(core, M.MAVLINK_MSG_ID_VFR_HUD).throttle == 0
    core.state.armed = True
    assert build(core, M.MAVLINK_MSG_ID_VFR_HUD).throttle == 58


def test_with_the_simulator_gone_nothing_reads_fresh() -> None:
    """Lockstep: the clock stops with the simulator, so freshness also needs the connection."""
    core = make_core()
    with_sample(core)
    core.state.baro_time_us = core.now_us
    core.state.height = HeightEstimate(last_baro_us=core.now_us)
    m = build(core, M.MAVLINK_MSG_ID_SYS_STATUS)
    assert m.onboard_control_sensors_health & M.MAV_SYS_STATUS_AHRS and _status(core)[2]
    assert build(core, M.MAVLINK_MSG_ID_VFR_HUD) is not None
    core.state.sim_connected = False  # same clock, no simulator
    m = build(core, M.MAVLINK_MSG_ID_SYS_STATUS)
    assert not m.onboard_control_sensors_health & M.MAV_SYS_STATUS_AHRS
    assert _status(core)[1:] == (False, False)  # not armable, barometer not healthy
    assert build(core, M.MAVLINK_MSG_ID_VFR_HUD) is None
    assert build(core, M.MAVLINK_MSG_ID_ALTITUDE) is None
