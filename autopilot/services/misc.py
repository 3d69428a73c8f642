"""Small services: TIMESYNC, MAVLink FTP (the component metadata), BA_DISTURBANCE.

- TIMESYNC (https://mavlink.io/en/services/timesync.html): a request (``tc1`` 0) is
  answered with our time in ns in ``tc1`` and the request's ``ts1``.
- FILE_TRANSFER_PROTOCOL (:class:`FtpService`): a read-only MAVLink FTP server
  (:mod:`autopilot.ftp_server`) offering the component metadata files of
  :mod:`autopilot.component_metadata`; the answers go to the requester.
- BA_DISTURBANCE from a ground station is forwarded to the simulator as it came, or
  refused with a STATUSTEXT when none is connected or when it is beyond the bounds of
  :class:`airframe.capability.Capability` (non-finite, longer than 600 s, more than twice
  the vehicle's deliverable torque or maximum thrust).
"""

from __future__ import annotations

from typing import Any

from airframe.capability import Capability
from autopilot.component_metadata import metadata_files
from autopilot.core import FlightCore
from autopilot.ftp_server import FtpServer
from autopilot.services.effects import Effect, Reply, Text, ToSim
from mavlink_dialect import mavlink

_M = mavlink


def timesync(core: FlightCore, msg: Any) -> list[Effect]:
    """A TIMESYNC request answered with our time (ns)."""
    if msg.tc1 != 0:
        return []
    return [Reply(_M.MAVLink_timesync_message(core.now_us * 1000, msg.ts1))]


class FtpService:
    """MAVLink FTP for one vehicle: its component metadata files, read-only."""

    def __init__(self, core: FlightCore, *, firmware_version: str) -> None:
        self.core = core
        self.files = metadata_files(core.params.definitions,
                                    firmware_version=firmware_version)
        self.server = FtpServer(self.files)

    def handle(self, msg: Any) -> list[Effect]:
        """FILE_TRANSFER_PROTOCOL for us (target system 0 or ours): the answers."""
        if msg.target_system not in (0, self.core.system_id):
            return []
        if getattr(msg, "target_component", 0) not in (0, self.core.component_id):
            return []
        return [Reply(_M.MAVLink_file_transfer_protocol_message(
            0, msg.get_srcSystem(), msg.get_srcComponent(), list(answer)))
            for answer in self.server.handle(bytes(msg.payload),
                                             (msg.get_srcSystem(), msg.get_srcComponent()))]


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
