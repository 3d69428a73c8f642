"""The lockstep gate in the process: the simulator's held messages, the turns, the timeout.

The state machine is :class:`autopilot.services.lockstep_gate.LockstepGate`; this is its
shell, owned by :class:`autopilot.sim_session.SimSession`:

- Every message of the simulator goes through :meth:`GcsLockstep.hold`.  While a ground
  station is joined, the first message of the simulator's next period (HIL_SENSOR,
  HIL_STATE_QUATERNION or ATTITUDE_QUATERNION: its sample) gives the turn of the last
  control step: ``BA_LOCKSTEP`` with that step's time to the holder, on its link and
  address, after everything else queued there.  If the step is not answered yet, that
  message and every one after it are queued in order (the simulator sends its next period
  only after our actuator command, so at most one period waits), and a wall-clock timer of
  ``COM_LS_GCS_T`` seconds starts: the only wall-clock wait (no simulated time passes while
  held).
- The holder's answer (:meth:`GcsLockstep.from_gcs`, called for every ground-station
  message before its service) is written to the flight log and, once it covers the last
  step, the queue is handled in order, up to the next period that must wait.
- The timer running out drops the holder with one STATUSTEXT warning; a holder whose UDP
  address stopped being a peer of its link (:data:`mavlink_dialect.udp_link.PEER_TIMEOUT_S`)
  is dropped at its next turn, also with a warning; a leave (param1 0) ends the hold at
  once.  The vehicle goes on alone.

The order a holder sees, step ``k`` at time ``t_k``: the step's telemetry (the streams,
sent as the step ends), then what the simulator said in answer to that step's command (its
STATUSTEXT, forwarded when they arrive, before its next sample: ``sim: released at t=t_k``
for the first armed command), then ``BA_LOCKSTEP(t_k)``.  So a ground station knows the
release before it answers the step the release names, and what it sends before answering
step ``k`` is applied at step ``k + 1``.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable
from typing import Any

from autopilot.core import FlightCore
from autopilot.flight_log import FlightLog
from autopilot.ground_stations import GroundStations
from autopilot.services.lockstep_gate import TEXT, TIMEOUT_PARAM, Holder, gate_of
from mavlink_dialect import mavlink
from mavlink_dialect.udp_link import UdpLink

_M = mavlink
_LOCKSTEP = _M.MAVLINK_MSG_ID_BA_LOCKSTEP
_PERIOD = frozenset({_M.MAVLINK_MSG_ID_HIL_SENSOR, _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                     _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION})
"""The messages of a simulator's period (its sample); the others are its events."""


class GcsLockstep:
    """The gate of one vehicle between its simulator link and its ground stations."""

    def __init__(self, core: FlightCore, ground: GroundStations, flight_log: FlightLog,
                 process: Callable[[Any], None]) -> None:
        self.core = core
        self.ground = ground
        self.flight_log = flight_log
        self.gate = gate_of(core)
        self.gate.on_release = self._released
        self._process = process  # the session's handling of one simulator message
        self._queue: deque[Any] = deque()
        self._draining = False
        self._timer: asyncio.TimerHandle | None = None
        self._peer_checked: Holder | None = None  # the holder whose address was looked at
        self._was_peer = False  # its address was a peer of its link then

    @property
    def held(self) -> int:
        """Messages of the simulator waiting for the holder's answer."""
        return len(self._queue)

    # ------------------------------------------------------------ simulator side
    def hold(self, msg: Any) -> bool:
        """True when the simulator's ``msg`` is held for the gate (queued, in order)."""
        if self._draining:
            return False
        if self._queue:
            self._queue.append(msg)
            return True
        if self.gate.holder is None or msg.get_msgId() not in _PERIOD:
            return False
        if self._period():
            self._queue.append(msg)
            return True
        return False

    def stepped(self, time_us: int) -> None:
        """A control step at simulated ``time_us`` ran (its telemetry is out)."""
        self.gate.stepped(time_us)

    def restart(self) -> None:
        """A new simulator connection: what the old one sent is dropped, nothing owed."""
        self._cancel_timer()
        self._queue.clear()
        self.gate.restart()

    def _period(self) -> bool:
        """The simulator's next period begins: the last step's turn; True if it must wait."""
        gate = self.gate
        turn, _ = gate.period_arrives()
        if turn is not None:
            self._give_turn(turn)
        if not gate.holding:
            return False
        if self._timer is None:
            timeout_s = float(self.core.params.value(TIMEOUT_PARAM))
            self._timer = asyncio.get_running_loop().call_later(
                timeout_s, self._timed_out, gate.owed_us, timeout_s)
        return True

    def _give_turn(self, time_us: int) -> None:
        holder = self.gate.holder
        assert holder is not None
        link, address = holder.where if isinstance(holder.where, tuple) else (None, None)
        if link is None:
            return
        if isinstance(link, UdpLink) and address is not None:
            peers = link.peers()
            if self._peer_checked is not holder:  # at its first turn: a peer then?
                self._peer_checked, self._was_peer = holder, address in peers
            elif self._was_peer and address not in peers:
                self.gate.drop()
                self.ground.statustext(_M.MAV_SEVERITY_WARNING, (
                    f"{TEXT}: ground station {holder.system_id}/{holder.component_id} lost: "
                    "dropped, the vehicle goes on"))
                return
        self.ground.reply(_M.MAVLink_ba_lockstep_message(
            time_us, holder.system_id, holder.component_id), link, address)

    # ------------------------------------------------------------ ground-station side
    def from_gcs(self, msg: Any, link: Any, address: Any) -> bool:
        """Note where a ground station's ``msg`` came from; True for a BA_LOCKSTEP (handled).

        The answer is written to the flight log; one of the holder that covers the last
        step lets the held messages go on, now.
        """
        gate = self.gate
        gate.origin = (link, address)
        if msg.get_msgId() != _LOCKSTEP:
            return False
        self.flight_log.write(self.core.now_us, msg.get_msgbuf())
        if self.core.for_us(msg) and gate.answer(msg.get_srcSystem(), msg.get_srcComponent(),
                                                 int(msg.time_usec), (link, address)):
            self._drain()
        return True

    # ------------------------------------------------------------ release
    def _released(self) -> None:
        """The holder left or was dropped: the held messages go on after this callback."""
        self._cancel_timer()
        try:
            asyncio.get_running_loop().call_soon(self._drain)
        except RuntimeError:  # no event loop (a test driving the objects): now
            self._drain()

    def _timed_out(self, owed_us: int, timeout_s: float) -> None:
        self._timer = None
        holder = self.gate.timed_out(owed_us)
        if holder is not None:
            self.ground.statustext(_M.MAV_SEVERITY_WARNING, (
                f"{TEXT}: no answer from ground station {holder.system_id}/"
                f"{holder.component_id} in {timeout_s:g} s: dropped, the vehicle goes on"))

    def _drain(self) -> None:
        """Handle the held messages in order, up to a period that must wait again."""
        self._cancel_timer()
        if self._draining:
            return
        self._draining = True
        try:
            queue = self._queue
            while queue:
                msg = queue[0]
                if self.gate.holder is not None and msg.get_msgId() in _PERIOD \
                        and self._period():
                    return
                queue.popleft()
                self._process(msg)
        finally:
            self._draining = False

    def _cancel_timer(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
