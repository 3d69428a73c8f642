"""Small services: TIMESYNC, MAVLink FTP (not offered), BA_DISTURBANCE to the simulator.

- TIMESYNC (https://mavlink.io/en/services/timesync.html): a request (``tc1`` 0) is
  answered with our time in ns in ``tc1`` and the request's ``ts1``.
- FILE_TRANSFER_PROTOCOL: no file system is offered: every request is NAKed with
  FILE_NOT_FOUND (MAVProxy then reads parameters with PARAM_*).
- BA_DISTURBANCE from a ground station is forwarded to the simulator as it came, or
  refused with a STATUSTEXT when none is connected or when it is beyond the bounds of
  :class:`airframe.capability.Capability` (non-finite, longer than 600 s, more than twice
  the vehicle's deliverable torque or maximum thrust).
"""

from __future__ import annotations

from typing import Any

from airframe.capability import Capability
from autopilot.core import FlightCore
from autopilot.services.effects import Effect, Reply, Text, ToSim
from mavlink_dialect import mavlink

_M = mavlink
FTP_NAK = 129
FTP_ERR_FILE_NOT_FOUND = 10
FTP_PAYLOAD_LEN = 251


def timesync(core: FlightCore, msg: Any) -> list[Effect]:
    """A TIMESYNC request answered with our time (ns)."""
    if msg.tc1 != 0:
        return []
    return [Reply(_M.MAVLink_timesync_message(core.now_us * 1000, msg.ts1))]


def ftp(core: FlightCore, msg: Any) -> list[Effect]:
    """A MAVLink FTP request NAKed with FILE_NOT_FOUND (the request's seq + 1 and session)."""
    if msg.target_system not in (0, core.system_id):
        return []
    req = bytes(msg.payload)
    seq = int.from_bytes(req[0:2], "little")
    payload = bytearray(FTP_PAYLOAD_LEN)
    payload[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
    payload[2] = req[2]  # session
    payload[3] = FTP_NAK
    payload[4] = 1  # size
    payload[5] = req[3]  # the request's opcode
    payload[12] = FTP_ERR_FILE_NOT_FOUND
    return [Reply(_M.MAVLink_file_transfer_protocol_message(
        0, msg.get_srcSystem(), msg.get_srcComponent(), list(payload)))]


def disturbance(core: FlightCore, msg: Any) -> list[Effect]:
    """BA_DISTURBANCE for this vehicle, forwarded to the simulator."""
    if msg.target_system not in (0, core.system_id):
        return []
    reason = Capability.of(core.vehicle).disturbance_reason(
        [float(v) for v in msg.torque_nm], [float(v) for v in msg.force_n],
        float(msg.duration_s))
    if reason is not None:
        return [Text(_M.MAV_SEVERITY_WARNING, f"disturbance refused: {reason}",
                     to_sender=True)]
    if not core.state.sim_connected:
        return [Text(_M.MAV_SEVERITY_WARNING, "disturbance: no simulator connected",
                     to_sender=True)]
    return [ToSim(msg)]
