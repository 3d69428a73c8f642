"""What a service asks the process to do: the effects of handling one message.

A service returns its effects in order; the process (:mod:`autopilot.app`) carries them
out: a reply to the sender on the link it came from, a broadcast to every ground station,
a STATUSTEXT (to everyone, or to the sender only), a message to the simulator, a save of
the parameters file.  Services stay testable without sockets: a test reads the list.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from mavlink_dialect import mavlink
from mavlink_dialect.constants import SIM_COMPONENT_ID


@dataclass(frozen=True, slots=True)
class Reply:
    """Send ``msg`` to the sender only."""

    msg: Any


@dataclass(frozen=True, slots=True)
class Broadcast:
    """Send ``msg`` on every ground-station link."""

    msg: Any


@dataclass(frozen=True, slots=True)
class Text:
    """A STATUSTEXT of MAV_SEVERITY ``severity``, to every ground station or the sender."""

    severity: int
    text: str
    to_sender: bool = False


@dataclass(frozen=True, slots=True)
class ToSim:
    """Forward ``msg`` to the simulator (the service checked that it is connected)."""

    msg: Any

    @classmethod
    def command(cls, sim_system_id: int | None, command: int,
                params: Sequence[float]) -> ToSim:
        """A COMMAND_LONG for the simulator (its system id once known, else broadcast 0)."""
        return cls(mavlink.MAVLink_command_long_message(
            sim_system_id if sim_system_id is not None else 0, SIM_COMPONENT_ID, command, 0,
            *params))


@dataclass(frozen=True, slots=True)
class SaveParams:
    """Write the parameters file (the values that differ from the defaults)."""


Effect = Reply | Broadcast | Text | ToSim | SaveParams
