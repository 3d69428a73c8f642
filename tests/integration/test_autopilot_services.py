"""The autopilot's services in process, over its real UDP links (no simulator)."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np

from airframe.vehicle import load_vehicle
from autopilot.app import Autopilot, AutopilotConfig
from autopilot.law import BoundedLaw, Gains
from mavlink_dialect import mavlink
from mavlink_dialect.links import encode_frame, make_codec
from mavlink_dialect.udp_link import UdpLink


def test_encode_advances_the_sequence_number() -> None:
    codec = make_codec(1, 1)
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    seqs = [encode_frame(codec, hb)[4] for _ in range(300)]
    assert seqs == [k % 256 for k in range(300)]


def test_batch_law_faults_when_the_error_quaternion_overflows() -> None:
    law = BoundedLaw(Gains.paper())
    q = np.array([[1e200, 1e200, 0.0, 0.0]])
    q_d = np.array([[1e200, 0.0, 1e200, 0.0]])
    out = law.torque_batch(q, np.zeros((1, 3)), q_d)
    scalar = law.torque(tuple(map(float, q[0])), (0.0, 0.0, 0.0), tuple(map(float, q_d[0])))
    assert scalar.fault and bool(out.fault[0])
    assert np.all(out.gamma_nm == 0.0)


async def _autopilot_and_client() -> tuple[Autopilot, UdpLink, list[Any]]:
    ap = Autopilot(AutopilotConfig(vehicle=load_vehicle(), sim=("127.0.0.1", 9),
                                   gcs_local=("127.0.0.1", 0), gcs_remote=None,
                                   api_local=("127.0.0.1", 0), api_remote=None))
    await ap.start()
    got: list[Any] = []
    client = UdpLink("test", 255, 190, lambda m, link, addr: got.append(m),
                     local=("127.0.0.1", 0), remote=ap.gcs_links[0].local)
    await client.open()
    return ap, client, got


async def _wait_for(got: list[Any], kind: str, n: int = 1, timeout_s: float = 2.0) -> list[Any]:
    for _ in range(int(timeout_s / 0.01)):
        found = [m for m in got if m.get_type() == kind]
        if len(found) >= n:
            return found
        await asyncio.sleep(0.01)
    raise AssertionError(f"no {kind} (got {[m.get_type() for m in got]})")


async def test_get_message_interval_denies_ids_that_are_not_message_ids() -> None:
    ap, client, got = await _autopilot_and_client()
    try:
        for p1 in (70000.0, -1.0, 30.7):
            client.send(mavlink.MAVLink_command_long_message(
                1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, p1, 0, 0, 0, 0, 0, 0))
        client.send(mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 30.0, 0, 0, 0, 0, 0, 0))
        acks = await _wait_for(got, "COMMAND_ACK", 4)
        assert [a.result for a in acks] == [mavlink.MAV_RESULT_DENIED] * 3 + [
            mavlink.MAV_RESULT_ACCEPTED]
        (interval,) = await _wait_for(got, "MESSAGE_INTERVAL")
        assert interval.message_id == 30 and interval.interval_us > 0
    finally:
        client.close()
        await ap.stop()


async def test_no_attitude_is_invented_before_the_first_sample() -> None:
    ap, client, got = await _autopilot_and_client()
    try:
        client.send(mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE,
            0, 0, 0, 0, 0, 0))
        (ack,) = await _wait_for(got, "COMMAND_ACK")
        assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        assert not [m for m in got if m.get_type() == "ATTITUDE"]
    finally:
        client.close()
        await ap.stop()


async def test_replies_carry_consecutive_sequence_numbers() -> None:
    ap, client, got = await _autopilot_and_client()
    try:
        client.send(mavlink.MAVLink_param_request_list_message(1, 1))
        values = await _wait_for(got, "PARAM_VALUE", ap.core.params.count)
        seqs = [m.get_seq() for m in values]
        assert seqs == [(seqs[0] + k) % 256 for k in range(len(seqs))]
    finally:
        client.close()
        await ap.stop()


def test_time_boot_ms_wraps_as_a_uint32() -> None:
    ap = Autopilot(AutopilotConfig(vehicle=load_vehicle(), lockstep=True))
    ap.clock.set_us(2**32 * 1000 + 5_000)  # 49.7 days and 5 ms
    assert ap.time_boot_ms == 5
