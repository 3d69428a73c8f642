"""The MAVLink parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET.

As PX4 answers them: the list is every PARAM_VALUE in index order; a read of an unknown
name or index is a PARAM_ERROR (DOES_NOT_EXIST) and a STATUSTEXT; an accepted set is
broadcast as PARAM_VALUE to every ground station (and saved when the vehicle has a params
file); a refused one is answered by a STATUSTEXT with the reason and the unchanged
PARAM_VALUE.  ``SIM_TWIST_TIME`` > 0 sends the ``SIM_TWIST_*`` torque to the simulator
for that many ms (the simulator disturbance as a parameter, for ground stations that can
only set parameters).
"""

from __future__ import annotations

from typing import Any

from autopilot.core import FlightCore
from autopilot.services.commands import disturbance_message
from autopilot.services.effects import Broadcast, Effect, Reply, SaveParams, Text, ToSim
from mavlink_dialect import mavlink
from mavlink_dialect.params_wire import PARAM_ID_LEN, param_name

_M = mavlink


class ParameterService:
    """The vehicle's parameters over MAVLink (no sockets: a decoded message in, effects out)."""

    def __init__(self, core: FlightCore, *, persistent: bool) -> None:
        self.core = core
        self.persistent = persistent
        """True when accepted changes are saved to a params file."""

    def param_value(self, index: int) -> Any:
        """PARAM_VALUE of the parameter at ``index``."""
        params = self.core.params
        p = params.get_index(index)
        assert p is not None
        return _M.MAVLink_param_value_message(p.name.encode(), p.wire, int(p.type),
                                              params.count, p.index)

    def all_values(self) -> list[Any]:
        """Every PARAM_VALUE in index order."""
        return [self.param_value(i) for i in range(self.core.params.count)]

    def request_list(self, msg: Any) -> list[Effect]:
        """PARAM_REQUEST_LIST: every PARAM_VALUE to the sender."""
        if not self.core.for_us(msg):
            return []
        return [Reply(m) for m in self.all_values()]

    def request_read(self, msg: Any) -> list[Effect]:
        """PARAM_REQUEST_READ by index (>= 0) or by name."""
        if not self.core.for_us(msg):
            return []
        params = self.core.params
        name = param_name(msg)
        p = params.get_index(msg.param_index) if msg.param_index >= 0 else params.get(name)
        if p is None:
            return self._unknown(name, msg.param_index, msg)
        return [Reply(self.param_value(p.index))]

    def set(self, msg: Any) -> list[Effect]:
        """PARAM_SET: checked by the store's rules (range, type, Theorem 1)."""
        core = self.core
        if not core.for_us(msg):
            return []
        name = param_name(msg)
        index = core.params.index_of(name)
        if index is None:
            return self._unknown(name, -1, msg)
        result = core.params.set_from_wire(name, msg.param_value)
        if not result.accepted:
            return [Text(_M.MAV_SEVERITY_WARNING, f"{name}: {result.reason}", to_sender=True),
                    Reply(self.param_value(index))]
        effects: list[Effect] = [Broadcast(self.param_value(index))]
        if self.persistent and result.changed:
            effects.append(SaveParams())
        twist_ms = int(result.value or 0) if name == "SIM_TWIST_TIME" else 0
        if twist_ms > 0:
            if core.state.sim_connected:
                torque = [float(core.params.value(f"SIM_TWIST_{a}")) for a in "XYZ"]
                effects.append(ToSim(disturbance_message(core.system_id, torque,
                                                         (0.0, 0.0, 0.0), twist_ms / 1000.0)))
            else:
                effects.append(Text(_M.MAV_SEVERITY_WARNING,
                                    "SIM_TWIST: no simulator connected", to_sender=True))
        return effects

    def _unknown(self, name: str, index: int, msg: Any) -> list[Effect]:
        error = _M.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                               name.encode()[:PARAM_ID_LEN], index,
                                               _M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
        return [Reply(error),
                Text(_M.MAV_SEVERITY_WARNING, f"unknown parameter {name or index}",
                     to_sender=True)]
