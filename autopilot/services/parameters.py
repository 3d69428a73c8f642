"""The MAVLink parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET.

As PX4 answers them: the list is every PARAM_VALUE in index order; a read of an unknown
name or index is a PARAM_ERROR (DOES_NOT_EXIST) and a STATUSTEXT; an accepted set is
broadcast as PARAM_VALUE to every ground station (and saved when the vehicle has a params
file); a refused one is answered by a STATUSTEXT with the reason (naming the parameter
once) and the unchanged PARAM_VALUE.  A PARAM_SET whose ``param_type`` is not the
parameter's is refused so (PX4: "param types mismatch"), never read as the other type.
``SIM_TWIST_TIME`` > 0 sends the ``SIM_TWIST_*`` torque to the simulator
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


def type_name(param_type: int) -> str:
    """MAV_PARAM_TYPE ``param_type`` as PX4 and QGroundControl print it: INT32, REAL32..."""
    entry = _M.enums["MAV_PARAM_TYPE"].get(int(param_type))
    return entry.name.removeprefix("MAV_PARAM_TYPE_") if entry else f"type {param_type}"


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
        index, d = core.params.index_of(name), core.params.definition(name)
        if index is None or d is None:
            return self._unknown(name, -1, msg)
        if int(msg.param_type) != int(d.type):
            # PX4's "param types mismatch", in one STATUSTEXT chunk (at most 49 characters)
            return self._refused(name, index, f"{name} is {type_name(d.type)}, not "
                                 f"{type_name(msg.param_type)}: refused")
        result = core.params.set_from_wire(name, msg.param_value)
        if not result.accepted:
            return self._refused(name, index, result.reason or "refused")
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

    def _refused(self, name: str, index: int, reason: str) -> list[Effect]:
        """A refused PARAM_SET: the reason (named once) and the unchanged PARAM_VALUE."""
        text = reason if reason.startswith((f"{name}:", f"{name} ")) else f"{name}: {reason}"
        return [Text(_M.MAV_SEVERITY_WARNING, text, to_sender=True),
                Reply(self.param_value(index))]

    def _unknown(self, name: str, index: int, msg: Any) -> list[Effect]:
        error = _M.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                               name.encode()[:PARAM_ID_LEN], index,
                                               _M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
        return [Reply(error),
                Text(_M.MAV_SEVERITY_WARNING, f"unknown parameter {name or index}",
                     to_sender=True)]
