"""The lockstep gate: a ground station inside the autopilot's lockstep (no sockets, no clock).

In lockstep the simulator and the autopilot run as fast as they can; a ground station
that streams setpoints or sends disturbances in reaction to telemetry would reach the
vehicle a load-dependent number of steps late.  A station that joins the gate
(``MAV_CMD_BA_GCS_LOCKSTEP`` param1 1) is waited for: the autopilot runs control step
``k + 1`` only after that station answered step ``k``'s ``BA_LOCKSTEP`` with a
``time_usec`` at least step ``k``'s.  Whatever it sends before its answer is applied at
step ``k + 1``, on any machine, under any load.

:class:`LockstepGate` is the state machine; :mod:`autopilot.gcs_lockstep` carries it out
(the queue of the simulator's messages, the sends, the one wall-clock timer).

- join: ACCEPTED; DENIED with a STATUSTEXT when the autopilot is not in lockstep (in real
  time a ground station must never delay a control step); TEMPORARILY_REJECTED while
  another station holds the gate (one holder at a time).  A join by the holder again is
  ACCEPTED (a retry whose ACK was lost).
- leave: param1 0 (ACCEPTED, also from a station that is not joined: nothing to leave),
  the holder's link lost (:meth:`LockstepGate.drop`), or no answer within ``COM_LS_GCS_T``
  seconds of wall time (:meth:`LockstepGate.timed_out`): the vehicle goes on alone.
- A step (:meth:`~LockstepGate.stepped`) is owed to the holder; its turn is given
  (``BA_LOCKSTEP`` sent) when the simulator's next period begins to arrive, after what the
  simulator said in answer to that step (its STATUSTEXT, e.g. the release), and that
  period is held while the step is not answered (:meth:`~LockstepGate.period_arrives`).
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from autopilot.services.effects import Effect, Text
from mavlink_dialect import mavlink

if TYPE_CHECKING:
    from autopilot.core import FlightCore
    from autopilot.services.commands import CommandService, Params
    from autopilot.streams import StreamTable

_M = mavlink
TIMEOUT_PARAM = "COM_LS_GCS_T"
"""The gate timeout parameter (s of wall time): a holder silent this long is dropped."""
TEXT = "lockstep gate"


@dataclass(frozen=True, slots=True)
class Holder:
    """The ground station in the gate: its ids and where it talks from (opaque here)."""

    system_id: int
    component_id: int
    where: Any = None
    """Set by the process: the link and the address the join came from."""


class LockstepGate:
    """Who holds the gate, the last step not yet answered, and whether it is waited for."""

    def __init__(self) -> None:
        self.holder: Holder | None = None
        self.origin: Any = None
        """Where the message being handled came from (set by the process before each)."""
        self.owed_us: int | None = None
        """Time of the last control step run while joined (None: none since the join)."""
        self.answered_us = -1
        """The greatest time the holder answered ("go on past")."""
        self.turn_given = True
        """The BA_LOCKSTEP of the owed step was sent (or there is none to send)."""
        self.on_release: Callable[[], None] | None = None
        """Called when the holder leaves or is dropped (what was held goes on)."""

    @property
    def holding(self) -> bool:
        """True while the last step is not answered: the next period must wait."""
        return self.holder is not None and self.owed_us is not None \
            and self.owed_us > self.answered_us

    def join(self, system_id: int, component_id: int, *, lockstep: bool
             ) -> tuple[int, str | None]:
        """MAV_RESULT of a join by ``system_id``/``component_id``, and a STATUSTEXT if any."""
        if not lockstep:
            return _M.MAV_RESULT_DENIED, (f"{TEXT}: refused: the autopilot runs in real time "
                                          "(a ground station never delays a control step)")
        holder = self.holder
        if holder is not None:
            if (holder.system_id, holder.component_id) == (system_id, component_id):
                return _M.MAV_RESULT_ACCEPTED, None
            return _M.MAV_RESULT_TEMPORARILY_REJECTED, (
                f"{TEXT}: refused: held by {holder.system_id}/{holder.component_id}")
        self.holder = Holder(system_id, component_id, self.origin)
        self.owed_us, self.answered_us, self.turn_given = None, -1, True
        return _M.MAV_RESULT_ACCEPTED, (f"{TEXT}: {system_id}/{component_id} joined: each "
                                        "control step waits for its answer")

    def leave(self, system_id: int, component_id: int) -> tuple[int, str | None]:
        """MAV_RESULT of a leave (param1 0), and a STATUSTEXT if any."""
        holder = self.holder
        if holder is None or (holder.system_id, holder.component_id) != (system_id,
                                                                          component_id):
            return _M.MAV_RESULT_ACCEPTED, None  # not joined: nothing to leave
        self.drop()
        return _M.MAV_RESULT_ACCEPTED, f"{TEXT}: {system_id}/{component_id} left"

    def drop(self) -> Holder | None:
        """Empty the gate (the holder left, was lost or timed out); returns who held it."""
        holder, self.holder = self.holder, None
        self.owed_us, self.answered_us, self.turn_given = None, -1, True
        if holder is not None and self.on_release is not None:
            self.on_release()
        return holder

    def restart(self) -> None:
        """A new simulator connection (its time may start again from 0): nothing owed."""
        self.owed_us, self.answered_us, self.turn_given = None, -1, True

    def stepped(self, time_us: int) -> None:
        """A control step at simulated ``time_us`` ran: owed to the holder, if any."""
        if self.holder is not None:
            self.owed_us = time_us
            self.turn_given = False

    def period_arrives(self) -> tuple[int | None, bool]:
        """A message of the simulator's next period (its sample) arrives.

        Returns the time of the turn to give now (BA_LOCKSTEP to send, once per step) or
        None, and whether the period must be held (the step is not answered yet).
        """
        turn = None
        if not self.turn_given and self.holder is not None:
            self.turn_given = True
            turn = self.owed_us
        return turn, self.holding

    def is_holder(self, system_id: int, component_id: int, where: Any = None) -> bool:
        """True when the message of ``system_id``/``component_id`` is the holder's."""
        h = self.holder
        return h is not None and h.system_id == system_id and h.component_id == component_id \
            and (where is None or h.where is None or _same_link(h.where, where))

    def answer(self, system_id: int, component_id: int, time_us: int,
               where: Any = None) -> bool:
        """The holder's BA_LOCKSTEP "go on past ``time_us``"; True when it ends a hold.

        A message of another station, or an older time than answered, changes nothing.
        """
        if not self.is_holder(system_id, component_id, where):
            return False
        was = self.holding
        self.answered_us = max(self.answered_us, time_us)
        return was and not self.holding

    def timed_out(self, owed_us: int) -> Holder | None:
        """The gate timeout of the turn at ``owed_us`` ran out: drop a holder still owing it."""
        if self.holding and self.owed_us == owed_us:
            return self.drop()
        return None


def _same_link(a: Any, b: Any) -> bool:
    """Two ``where`` of the process: the same link (the first item of each)."""
    if isinstance(a, tuple) and isinstance(b, tuple) and a and b:
        return a[0] is b[0]
    return a == b


_GATES: weakref.WeakKeyDictionary[Any, LockstepGate] = weakref.WeakKeyDictionary()


def gate_of(core: FlightCore) -> LockstepGate:
    """The gate of one vehicle (made on first use; it lives as long as the core)."""
    gate = _GATES.get(core)
    if gate is None:
        gate = _GATES[core] = LockstepGate()
    return gate


def command(service: CommandService, p: Params, streams: StreamTable | None,
            effects: list[Effect], after: list[Any]) -> int:
    """MAV_CMD_BA_GCS_LOCKSTEP: param1 1 join, 0 leave (another value DENIED with a text)."""
    core = service.core
    system_id, component_id = service._sender
    gate = gate_of(core)
    if p[0] == 1.0:
        result, text = gate.join(system_id, component_id, lockstep=core.lockstep)
    elif p[0] == 0.0:
        result, text = gate.leave(system_id, component_id)
    else:
        result, text = _M.MAV_RESULT_DENIED, f"{TEXT}: param1 must be 1 (join) or 0 (leave)"
    if text is not None:
        severity = _M.MAV_SEVERITY_INFO if result == _M.MAV_RESULT_ACCEPTED \
            else _M.MAV_SEVERITY_WARNING
        effects.append(Text(severity, text, to_sender=result != _M.MAV_RESULT_ACCEPTED))
    return result
