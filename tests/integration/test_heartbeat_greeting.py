"""A ground station is greeted by a HEARTBEAT at its first one, not at the next 1 Hz one.

The autopilot in process over its real UDP links, no simulator, no default remote: the
idle 1 Hz heartbeat is pushed out of the test's reach, so the only HEARTBEAT the ground
station can get is the answer to its first.
"""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

import autopilot.app
from airframe.vehicle import load_vehicle
from autopilot.app import Autopilot, AutopilotConfig
from mavlink_dialect import mavlink
from mavlink_dialect.udp_link import UdpLink

GCS_HEARTBEAT = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS,
                                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


async def _heartbeats(got: list[Any], n: int, timeout_s: float = 10.0) -> list[Any]:
    async with asyncio.timeout(timeout_s):
        while len([m for m in got if m.get_type() == "HEARTBEAT"]) < n:
            await asyncio.sleep(0.005)
    return [m for m in got if m.get_type() == "HEARTBEAT"]


async def test_a_new_peer_is_greeted_once(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(autopilot.app, "IDLE_HEARTBEAT_S", 3600.0)
    ap = Autopilot(AutopilotConfig(vehicle=load_vehicle(), sim=("127.0.0.1", 9),
                                   gcs_local=("127.0.0.1", 0), gcs_remote=None,
                                   api_local=("127.0.0.1", 0), api_remote=None))
    await ap.start()
    got: list[Any] = []
    other: list[Any] = []
    client = UdpLink("gcs", 255, 190, lambda m, link, addr: got.append(m),
                     local=("127.0.0.1", 0), remote=ap.gcs_links[0].local)
    second = UdpLink("gcs2", 255, 191, lambda m, link, addr: other.append(m),
                     local=("127.0.0.1", 0), remote=ap.gcs_links[0].local)
    await client.open()
    await second.open()
    try:
        await asyncio.sleep(0.2)
        assert got == []  # nothing for a station that said nothing
        client.send(GCS_HEARTBEAT)
        (hb,) = await _heartbeats(got, 1)
        assert hb.get_srcSystem() == 1 and hb.type == mavlink.MAV_TYPE_QUADROTOR
        client.send(GCS_HEARTBEAT)  # a peer already: no second greeting
        second.send(GCS_HEARTBEAT)  # a new one: greeted too
        await _heartbeats(other, 1)
        await asyncio.sleep(0.2)
        assert len(await _heartbeats(got, 1)) == 1
    finally:
        client.close()
        second.close()
        await ap.stop()


async def test_a_held_socket_keeps_its_port_and_what_arrived_before_the_link() -> None:
    """``UdpLink.open(sock)`` (``gcs fly``): the port is never free, an early frame kept."""
    import socket

    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    sender = UdpLink("ap", 1, 1, lambda m, link, addr: None, local=("127.0.0.1", 0),
                     remote=("127.0.0.1", port))
    await sender.open()
    got: list[Any] = []
    link = UdpLink("gcs", 255, 190, lambda m, link_, addr: got.append(m),
                   local=("127.0.0.1", port))
    try:
        sender.send(GCS_HEARTBEAT)  # before the link exists: queued in the held socket
        await asyncio.sleep(0.05)
        await link.open(holder)
        assert link.local == ("127.0.0.1", port)
        assert len(await _heartbeats(got, 1)) == 1
    finally:
        link.close()
        sender.close()
        holder.close()
