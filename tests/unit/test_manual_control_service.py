"""Stick input (MANUAL_CONTROL, RC_CHANNELS_OVERRIDE) through the services, without sockets."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from vehicle_core import from_gcs, make_core, with_sample

from autopilot import quaternion as quat
from autopilot.core import FlightCore
from autopilot.manual import Sticks, channel_sticks, stick_pulses
from autopilot.modes import FlightMode, MainMode
from autopilot.prearm import arming_denied
from autopilot.services import Services
from autopilot.services.effects import Reply, Text
from autopilot.services.manual_control import (
    BAD_TEXT_INTERVAL_US,
    apply_override,
    manual_control_sticks,
)
from autopilot.streams import LinkKind, StreamTable, default_rates_hz
from autopilot.telemetry_source import build
from mavlink_dialect import mavlink as M
from mavlink_dialect.constants import FORCE_ARM_DISARM_MAGIC
from mavlink_dialect.params_wire import ParamType, encode_wire

KEEP, RELEASE_HI = 65535, 65534


def manual(x: int = 0, y: int = 0, z: int = 500, r: int = 0, target: int = 1) -> Any:
    return from_gcs(M.MAVLink_manual_control_message(target, x, y, z, r, 0))


def override(*chans: int, target: tuple[int, int] = (1, 1), hi: int = 0) -> Any:
    low = (*chans, *([0] * (8 - len(chans))))
    return from_gcs(M.MAVLink_rc_channels_override_message(*target, *low, *([hi] * 10)))


def arm(services: Services, force: bool = False) -> Any:
    msg = from_gcs(M.MAVLink_command_long_message(
        1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0,
        FORCE_ARM_DISARM_MAGIC if force else 0.0, 0, 0, 0, 0, 0))
    effects = services.handle(msg)
    (ack,) = [e.msg for e in effects if isinstance(e, Reply)]
    return ack.result, [e.text for e in effects if isinstance(e, Text)]


def set_param(services: Services, name: str, value: float, kind: ParamType) -> None:
    effects = services.handle(from_gcs(M.MAVLink_param_set_message(
        1, 1, name.encode(), encode_wire(value, kind), int(kind))))
    assert not [e for e in effects if isinstance(e, Text)], effects


@pytest.fixture
def core() -> FlightCore:
    return make_core()


@pytest.fixture
def services(core: FlightCore) -> Services:
    return Services(core, persistent_params=False)


def advance(core: FlightCore, dt_s: float) -> None:
    core.clock.set_us(core.now_us + round(dt_s * 1e6))  # type: ignore[attr-defined]


# ----------------------------------------------------------------------------- MANUAL_CONTROL
def test_manual_control_sets_the_sticks_and_their_time(core: FlightCore,
                                                       services: Services) -> None:
    assert services.handles("MANUAL_CONTROL") and core.state.sticks is None
    assert services.handle(manual(x=300, y=-500, z=750, r=1000)) == []
    assert core.state.sticks == Sticks(0.3, -0.5, 0.75, 1.0)
    assert core.state.sticks_us == core.now_us
    advance(core, 0.02)
    services.handle(manual(target=0))  # 0: every system, as PX4's receiver takes it
    assert core.state.sticks == Sticks(0.0, 0.0, 0.5, 0.0)
    assert core.state.sticks_us == core.now_us


def test_manual_control_for_another_system_is_ignored(core: FlightCore,
                                                      services: Services) -> None:
    assert services.handle(manual(y=500, target=2)) == []
    assert core.state.sticks is None and core.state.sticks_us is None


def test_invalid_axis_reads_centred() -> None:
    assert manual_control_sticks(32767, 32767, 32767, 32767) == Sticks(0.0, 0.0, 0.5, 0.0)
    assert manual_control_sticks(1000, -1000, 0, 32767) == Sticks(1.0, -1.0, 0.0, 0.0)


@pytest.mark.parametrize(("axes", "word"), [((1001, 0, 500, 0), "x = 1001"),
                                             ((0, -1001, 500, 0), "y = -1001"),
                                             ((0, 0, -1, 0), "z = -1 outside 0..1000"),
                                             ((0, 0, 1001, 0), "z = 1001"),
                                             ((0, 0, 500, -32768), "r = -32768")])
def test_out_of_range_manual_control_is_ignored_with_one_text(
        core: FlightCore, services: Services, axes: tuple[int, int, int, int],
        word: str) -> None:
    services.handle(manual(y=200))
    before = (core.state.sticks, core.state.sticks_us)
    advance(core, 0.02)
    (text,) = services.handle(manual(*axes))
    assert isinstance(text, Text) and text.to_sender and text.severity == M.MAV_SEVERITY_WARNING
    assert "MANUAL_CONTROL ignored" in text.text and word in text.text
    assert (core.state.sticks, core.state.sticks_us) == before
    # A stream of bad messages: no more texts for BAD_TEXT_INTERVAL_US, then one again.
    for _ in range(50):
        advance(core, 0.02)
        assert services.handle(manual(*axes)) == []
    advance(core, BAD_TEXT_INTERVAL_US / 1e6)
    assert len(services.handle(manual(*axes))) == 1
    # A good message ends the run: the next bad one is reported at once.
    services.handle(manual())
    assert len(services.handle(manual(*axes))) == 1


@given(st.integers(-32768, 32767), st.integers(-32768, 32767), st.integers(-32768, 32767),
       st.integers(-32768, 32767))
def test_any_axes_give_sticks_in_range_or_a_reason(x: int, y: int, z: int, r: int) -> None:
    out = manual_control_sticks(x, y, z, r)
    if isinstance(out, str):
        assert "outside" in out
    else:
        assert -1 <= out.x <= 1 and -1 <= out.y <= 1 and 0 <= out.z <= 1 and -1 <= out.r <= 1


# ----------------------------------------------------------------------- RC_CHANNELS_OVERRIDE
def test_mavproxy_rc_1_1750_rolls_right_others_rest_centred(core: FlightCore,
                                                            services: Services) -> None:
    # MAVProxy's "rc 1 1750": channel 1 set, the other 17 sent as 0.
    assert services.handle(override(1750)) == []
    assert core.state.sticks == Sticks(0.0, 0.5, 0.5, 0.0)
    assert core.state.sticks_us == core.now_us


def test_override_pwm_mapping_and_clamp(core: FlightCore, services: Services) -> None:
    services.handle(override(1000, 2000, 1250, 1600))
    assert core.state.sticks == pytest.approx(Sticks(1.0, -1.0, 0.25, 0.2))
    services.handle(override(900, 2100, 2400, 500))  # valid pulses beyond RC_MIN/RC_MAX
    assert core.state.sticks == pytest.approx(Sticks(1.0, -1.0, 1.0, -1.0))


def test_override_keep_and_release(core: FlightCore, services: Services) -> None:
    svc = services.manual
    services.handle(override(1750, 1400, 1000, 1500))
    services.handle(override(KEEP, 1600, KEEP, KEEP))  # UINT16_MAX: no change
    assert core.state.sticks == pytest.approx(Sticks(0.2, 0.5, 0.0, 0.0))
    services.handle(override(KEEP, KEEP, 0, KEEP))  # 0 on 1-8: release -> rests at centre
    assert core.state.sticks == pytest.approx(Sticks(0.2, 0.5, 0.5, 0.0))
    assert svc.channels[2] is None
    # Channels 9-18: 0 and UINT16_MAX keep, UINT16_MAX - 1 releases.
    services.handle(override(KEEP, KEEP, KEEP, KEEP, hi=1300))
    assert svc.channels[8:] == [1300] * 10
    services.handle(override(KEEP, KEEP, KEEP, KEEP, hi=0))
    services.handle(override(KEEP, KEEP, KEEP, KEEP, hi=KEEP))
    assert svc.channels[8:] == [1300] * 10
    services.handle(override(KEEP, KEEP, KEEP, KEEP, hi=RELEASE_HI))
    assert svc.channels[8:] == [None] * 10


def test_override_never_set_on_mapped_channels_gives_no_sticks(core: FlightCore,
                                                               services: Services) -> None:
    assert services.handle(override(0, 0, 0, 0, 1800, 1200)) == []  # channels 5, 6 only
    assert core.state.sticks is None and core.state.sticks_us is None
    services.handle(override(1600))
    t = core.state.sticks_us
    advance(core, 0.1)
    services.handle(override(0))  # all four released: no sticks, the last ones age
    assert core.state.sticks_us == t


def test_rc_map_moves_the_sticks(core: FlightCore, services: Services) -> None:
    set_param(services, "RC_MAP_ROLL", 5, ParamType.INT32)
    set_param(services, "RC_MAP_THROTTLE", 1, ParamType.INT32)
    services.handle(override(1200, 1500, 1500, 1500, 2000))
    assert core.state.sticks == pytest.approx(Sticks(0.0, 1.0, 0.2, 0.0))
    effects = services.handle(from_gcs(M.MAVLink_param_set_message(
        1, 1, b"RC_MAP_YAW", encode_wire(19, ParamType.INT32), int(ParamType.INT32))))
    assert any(isinstance(e, Text) and "RC_MAP_YAW" in e.text for e in effects)
    assert core.params.value("RC_MAP_YAW") == 4


def test_bad_pulse_ignores_the_message_with_a_text(core: FlightCore,
                                                   services: Services) -> None:
    services.handle(override(1600))
    held = list(services.manual.channels)
    (text,) = services.handle(override(1700, 3000))
    assert isinstance(text, Text) and "channel 2 = 3000 us outside 500..2500" in text.text
    assert services.manual.channels == held
    assert core.state.sticks == pytest.approx(Sticks(0.0, 0.2, 0.5, 0.0))
    assert services.handle(override(1700, 3000)) == []  # the same run: silent


def test_override_for_another_vehicle_is_ignored(core: FlightCore, services: Services) -> None:
    assert services.handle(override(1750, target=(2, 1))) == []
    assert services.handle(override(1750, target=(1, 2))) == []
    assert core.state.sticks is None
    services.handle(override(1750, target=(0, 0)))
    assert core.state.sticks is not None


@given(st.lists(st.integers(0, 65535), min_size=18, max_size=18))
def test_any_override_is_applied_whole_or_refused(raw: list[int]) -> None:
    channels: list[int | None] = [1500] * 18
    reason = apply_override(channels, raw)
    if reason is None:
        assert all(c is None or 1000 <= c <= 2000 for c in channels)
        sticks = channel_sticks(channels, (1, 2, 3, 4))
        assert sticks is None or (-1 <= sticks.y <= 1 and 0 <= sticks.z <= 1)
    else:
        assert channels == [1500] * 18 and "outside" in reason


def test_stick_pulses_invert_channel_sticks() -> None:
    sticks = Sticks(0.3, -0.5, 0.75, 1.0)
    pulses = stick_pulses(sticks, (1, 2, 3, 4))
    assert pulses[:4] == [1250, 1650, 1750, 2000] and pulses[4:] == [65535] * 14
    back = channel_sticks([None if p == 65535 else p for p in pulses], (1, 2, 3, 4))
    assert back == pytest.approx(sticks)


# ----------------------------------------------------------------------------- telemetry
def test_rc_channels_echo_while_fresh(core: FlightCore, services: Services) -> None:
    assert build(core, M.MAVLINK_MSG_ID_RC_CHANNELS) is None  # no sticks
    services.handle(manual(x=-200, y=500, z=250, r=-1000))
    msg = build(core, M.MAVLINK_MSG_ID_RC_CHANNELS)
    assert msg.get_type() == "RC_CHANNELS" and msg.chancount == 4 and msg.rssi == 255
    assert (msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw) == (1750, 1400, 1250,
                                                                            1000)
    assert msg.chan5_raw == 65535 and msg.time_boot_ms == core.time_boot_ms
    advance(core, 0.6)  # older than COM_RC_LOSS_T (0.5 s): no longer in use
    assert build(core, M.MAVLINK_MSG_ID_RC_CHANNELS) is None


def test_rc_channels_is_streamed_at_px4_rates() -> None:
    assert default_rates_hz(LinkKind.NORMAL)[M.MAVLINK_MSG_ID_RC_CHANNELS] == 5.0
    assert default_rates_hz(LinkKind.ONBOARD)[M.MAVLINK_MSG_ID_RC_CHANNELS] == 20.0
    table = StreamTable(LinkKind.NORMAL, loop_period_us=13158)
    assert table.interval_us(M.MAVLINK_MSG_ID_RC_CHANNELS) == 200_000


# ----------------------------------------------------------------------------- arming
def test_stabilized_arming_needs_the_throttle_low(core: FlightCore, services: Services) -> None:
    with_sample(core)
    assert core.mode.main_mode is MainMode.STABILIZED
    services.handle(manual(z=500))
    result, texts = arm(services)
    assert result == M.MAV_RESULT_TEMPORARILY_REJECTED and not core.state.armed
    assert texts == ["Arming denied: high throttle"]
    services.handle(manual(z=100))  # stick -0.8: not below it
    assert arm(services)[0] == M.MAV_RESULT_TEMPORARILY_REJECTED
    services.handle(manual(z=99))
    assert arm(services) == (M.MAV_RESULT_ACCEPTED, ["armed"]) and core.state.armed
    services.handle(manual(z=900))  # armed: throttle up is flying, not arming
    assert arm(services)[0] == M.MAV_RESULT_ACCEPTED and core.state.armed


def test_rc_override_throttle_counts_too(core: FlightCore, services: Services) -> None:
    with_sample(core)
    services.handle(override(1500, 1500, 1500, 1500))
    assert arm(services)[0] == M.MAV_RESULT_TEMPORARILY_REJECTED
    services.handle(override(KEEP, KEEP, 1000, KEEP))
    assert arm(services)[0] == M.MAV_RESULT_ACCEPTED


def test_no_or_lost_sticks_and_forced_arm_skip_the_check(core: FlightCore,
                                                          services: Services) -> None:
    with_sample(core)
    assert arming_denied(core) is None  # no sticks ever: nothing to check
    services.handle(manual(z=1000))
    assert arming_denied(core) == "Arming denied: high throttle"
    assert arm(services, force=True)[0] == M.MAV_RESULT_ACCEPTED
    core.state.armed = False
    advance(core, 0.5)  # as old as COM_RC_LOSS_T: lost, PX4 skips the check
    assert arming_denied(core) is None
    assert arm(services)[0] == M.MAV_RESULT_ACCEPTED


def test_altitude_mode_needs_the_throttle_at_or_below_centre(core: FlightCore) -> None:
    with_sample(core)
    core.modes.mode = FlightMode.ALTCTL
    for z, denied in ((0.0, False), (0.5, False), (0.6, False), (0.61, True), (1.0, True)):
        core.state.sticks, core.state.sticks_us = Sticks(0, 0, z, 0), core.now_us
        expected = "Arming denied: throttle above center" if denied else None
        assert arming_denied(core) == expected, z


def test_modes_without_sticks_skip_the_check(core: FlightCore) -> None:
    with_sample(core)
    core.state.sticks, core.state.sticks_us = Sticks(0, 0, 1.0, 0), core.now_us
    for mode in (FlightMode.OFFBOARD, FlightMode.HOLD):
        core.modes.mode = mode
        assert arming_denied(core) is None


# ----------------------------------------------------------------------------- the step
def test_the_control_step_flies_the_sticks_of_either_message(core: FlightCore,
                                                             services: Services) -> None:
    with_sample(core)
    services.handle(manual(y=500, z=750))
    core.step()
    roll, pitch, yaw = (math.degrees(a) for a in quat.euler_zyx(core.state.q_ref))
    assert (roll, pitch, yaw) == pytest.approx((17.5, 0.0, 0.0), abs=1e-9)
    hover = core.hover_thrust
    thr_max = float(core.params.value("MPC_THR_MAX"))
    assert core.state.thrust == pytest.approx(hover + 0.5 * (thr_max - hover))
    services.handle(override(1500, 1800, 1500, 1500))  # pitch channel: nose down 0.6
    core.step()
    roll, pitch, yaw = (math.degrees(a) for a in quat.euler_zyx(core.state.q_ref))
    assert (roll, pitch) == pytest.approx((0.0, -0.6 * 35.0), abs=1e-9)
    assert core.state.thrust == pytest.approx(hover)
