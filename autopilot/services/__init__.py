"""The vehicle's MAVLink services: a decoded message in, effects out (no sockets).

:class:`Services` routes each message a ground station sends to its service: commands
(:mod:`~autopilot.services.commands`), parameters (:mod:`~autopilot.services.parameters`),
the offboard setpoint (:mod:`~autopilot.services.setpoints`), the sticks (MANUAL_CONTROL,
RC_CHANNELS_OVERRIDE: :mod:`~autopilot.services.manual_control`), SET_MODE
(:mod:`~autopilot.services.mode_requests`), missions (:mod:`~autopilot.services.missions`)
and TIMESYNC, FTP and disturbances (:mod:`~autopilot.services.misc`).  Each returns its
:mod:`~autopilot.services.effects` in order; the process carries them out.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from autopilot.core import FlightCore
from autopilot.services import misc, missions
from autopilot.services.commands import CommandService
from autopilot.services.effects import Effect
from autopilot.services.manual_control import ManualControlService
from autopilot.services.mode_requests import set_mode
from autopilot.services.parameters import ParameterService
from autopilot.services.setpoints import set_attitude_target
from autopilot.services.signing import SigningService
from autopilot.streams import StreamTable
from autopilot.telemetry import VERSION


class Services:
    """Every service of one vehicle, by MAVLink message name."""

    def __init__(self, core: FlightCore, *, persistent_params: bool) -> None:
        self.core = core
        self.commands = CommandService(core)
        self.parameters = ParameterService(core, persistent=persistent_params)
        on = self._on = dict[str, Callable[[Any, "StreamTable | None"], list[Effect]]]()
        on["COMMAND_LONG"] = on["COMMAND_INT"] = self.commands.handle
        on["PARAM_REQUEST_LIST"] = lambda m, s: self.parameters.request_list(m)
        on["PARAM_REQUEST_READ"] = lambda m, s: self.parameters.request_read(m)
        on["PARAM_SET"] = lambda m, s: self.parameters.set(m)
        self.signing = SigningService(core, None)  # its key file: set by the process
        on["SETUP_SIGNING"] = lambda m, s: self.signing.setup_signing(m)
        self.manual = ManualControlService(core)
        on["MANUAL_CONTROL"] = lambda m, s: self.manual.manual_control(m)
        on["RC_CHANNELS_OVERRIDE"] = lambda m, s: self.manual.rc_channels_override(m)
        self.ftp = misc.FtpService(core, firmware_version=".".join(map(str, VERSION)))
        on["FILE_TRANSFER_PROTOCOL"] = lambda m, s: self.ftp.handle(m)
        for name, service in (("SET_ATTITUDE_TARGET", set_attitude_target),
                              ("SET_MODE", set_mode),
                              ("MISSION_REQUEST_LIST", missions.request_list),
                              ("MISSION_CLEAR_ALL", missions.clear_all),
                              ("MISSION_COUNT", missions.count),
                              ("MISSION_ITEM", missions.item),
                              ("MISSION_ITEM_INT", missions.item),
                              ("MISSION_SET_CURRENT", missions.set_current),
                              ("TIMESYNC", misc.timesync),
                              ("BA_DISTURBANCE", misc.disturbance)):
            on[name] = self._bind(service)

    def _bind(self, service: Callable[[FlightCore, Any], list[Effect]]
              ) -> Callable[[Any, StreamTable | None], list[Effect]]:
        return lambda msg, streams: service(self.core, msg)

    def handles(self, msg_type: str) -> bool:
        """True for the messages a service answers (the others are ignored, not logged)."""
        return msg_type in self._on

    def handle(self, msg: Any, streams: StreamTable | None = None) -> list[Effect]:
        """The effects of one message; ``streams`` is the stream table of its link."""
        service = self._on.get(msg.get_type())
        return [] if service is None else service(msg, streams)
