"""The streams' payloads give the frames of the telemetry messages, byte for byte (issue 15)."""

from __future__ import annotations

import pytest
from vehicle_core import make_core, with_sample

from autopilot import telemetry_source
from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.links import encode_frame, make_codec


@pytest.mark.parametrize("armed", [False, True])
def test_every_fast_message_frames_as_its_pymavlink_message(armed: bool) -> None:
    core = make_core()
    with_sample(core, (0.96, 0.12, -0.2, 0.15))
    st = core.state
    st.armed = armed
    st.baro_height_m, st.baro_time_us = 1.25, core.now_us
    core.step()
    core.clock.set_us(core.now_us + 13_158)
    core.step()
    built = 0
    for msg_id in telemetry_source.FAST:
        slow = telemetry_source.build(core, msg_id)
        fast = telemetry_source.build(core, msg_id, fast=True)
        if slow is None:
            assert fast is None
            continue
        built += 1
        if fastcodec.ENABLED:  # BA_FASTCODEC=0: the fast path builds pymavlink's messages
            assert isinstance(fast, fastcodec.Payload) and fast.id == msg_id
        assert encode_frame(make_codec(1, 1), fast) == encode_frame(make_codec(1, 1), slow)
    assert built >= len(telemetry_source.FAST) - 1  # RC_CHANNELS: no sticks


def test_requests_still_get_pymavlink_messages() -> None:
    core = make_core()
    with_sample(core)
    msg = telemetry_source.build(core, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
    assert msg.get_type() == "ATTITUDE_QUATERNION" and msg.q1 == 1.0
