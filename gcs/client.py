"""A small asyncio ground-station client: one UDP link, one vehicle, commands with ACKs.

The client listens where a ground station listens (PX4's GCS port 14550 by default) and
talks to the first vehicle that sends it a HEARTBEAT, as QGroundControl does.  Messages
are delivered to subscribers as they arrive (``subscribe``), never polled.  With a signing
key file (``signing=``) every frame sent is signed, on a link id of its own (random, so
that two tools at once are two streams), and unsigned frames received are dropped.

In the vehicle's lockstep gate (:meth:`GcsClient.join_lockstep`, a lockstep stack only) the
client answers each BA_LOCKSTEP of the vehicle after handing it to the subscribers: what a
subscriber sends in reaction to a step's messages, synchronously, is applied at the next
control step, whatever the machine's load (:mod:`autopilot.services.lockstep_gate`).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from mavlink_dialect import mavlink
from mavlink_dialect.constants import (
    AUTOPILOT_COMPONENT_ID,
    FORCE_ARM_DISARM_MAGIC,
    GCS_COMPONENT_ID,
    GCS_SYSTEM_ID,
)
from mavlink_dialect.links import Address, Link
from mavlink_dialect.signing import KeyFile, station_signing
from mavlink_dialect.udp_link import UdpLink


class LinkTimeout(TimeoutError):
    """The vehicle did not answer in time."""


class GcsClient:
    """Ground-station end of a MAVLink UDP link."""

    def __init__(self, local: Address = ("127.0.0.1", 14550), *,
                 remote: Address | None = None, system_id: int = GCS_SYSTEM_ID,
                 component_id: int = GCS_COMPONENT_ID, signing: KeyFile | None = None) -> None:
        self.keys = signing
        self.link = UdpLink("gcs", system_id, component_id, self._on_message, local=local,
                            remote=remote, signing=station_signing(signing))
        self.vehicle: Address | None = remote
        self._remote = remote  # the endpoint given (udpout), for the messages
        self.target_system = 1
        self.target_component = AUTOPILOT_COMPONENT_ID
        self._subscribers: dict[str, list[Callable[[Any], None]]] = defaultdict(list)
        self._heartbeat = asyncio.Event()
        self.unsigned_to_signing = False
        self.answering_lockstep = False
        """True while the client answers the vehicle's BA_LOCKSTEP (in its lockstep gate)."""

    async def open(self, sock: socket.socket | None = None) -> GcsClient:
        """Bind the local port, or take ``sock``, bound already (:meth:`UdpLink.open`)."""
        await self.link.open(sock)
        return self

    def close(self) -> None:
        """Close the socket (and write the signing timestamp)."""
        self.link.close()
        if self.keys is not None:
            self.keys.close()

    @property
    def local(self) -> Address:
        """Bound local address."""
        return self.link.local

    def _on_message(self, msg: Any, link: Link, address: Address | None) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT_COMPONENT_ID \
                and not self._heartbeat.is_set():
            self.vehicle = address
            self.link.remote = address
            self.target_system = msg.get_srcSystem()
            self._heartbeat.set()
            self._note_signing(msg)
        self._dispatch(msg, kind)

    def _dispatch(self, msg: Any, kind: str) -> None:
        """Hand ``msg`` to its subscribers, then answer a lockstep turn addressed to us."""
        try:
            for fn in (*self._subscribers.get(kind, ()), *self._subscribers.get("*", ())):
                fn(msg)
        finally:  # a failing subscriber (logged by the link) does not stall the vehicle
            if kind == "BA_LOCKSTEP" and self.answering_lockstep \
                    and msg.target_system == self.link.codec.srcSystem \
                    and msg.target_component == self.link.codec.srcComponent:
                # after the subscribers: what they sent for this step goes before the answer
                self.send(mavlink.MAVLink_ba_lockstep_message(
                    msg.time_usec, msg.get_srcSystem(), msg.get_srcComponent()))

    def _note_signing(self, heartbeat: Any) -> None:
        """Remember that the vehicle signs while we do not (it then drops what we send)."""
        buf = heartbeat.get_msgbuf()
        self.unsigned_to_signing = self.keys is None and buf[0] == 0xFD and bool(buf[2] & 1)

    def silence_hint(self) -> str:
        """Why the vehicle may not answer, when we know (empty otherwise)."""
        if self.unsigned_to_signing:
            return " (the vehicle signs its frames: give --signing-key FILE)"
        return ""

    def subscribe(
        self, kinds: str | Iterable[str], fn: Callable[[Any], None]
    ) -> Callable[[], None]:
        """Call ``fn(msg)`` for each message of these types (``"*"``: all); returns the undo."""
        names = [kinds] if isinstance(kinds, str) else list(kinds)
        for name in names:
            self._subscribers[name].append(fn)

        def unsubscribe() -> None:
            for name in names:
                with contextlib.suppress(ValueError):
                    self._subscribers[name].remove(fn)

        return unsubscribe

    async def wait_message(self, kind: str, timeout_s: float,
                           predicate: Callable[[Any], bool] = lambda m: True) -> Any:
        """The next message of type ``kind`` that satisfies ``predicate``."""
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()

        def take(msg: Any) -> None:
            if not fut.done() and predicate(msg):
                fut.set_result(msg)

        unsubscribe = self.subscribe(kind, take)
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except TimeoutError:
            raise LinkTimeout(f"no {kind} within {timeout_s:g} s") from None
        finally:
            unsubscribe()

    async def wait_heartbeat(self, timeout_s: float = 10.0) -> None:
        """Wait until a vehicle has sent a HEARTBEAT (and is our target from then on)."""
        try:
            await asyncio.wait_for(self._heartbeat.wait(), timeout_s)
        except TimeoutError:
            here = f"udp:{self.local[0]}:{self.local[1]}"
            where = here if self._remote is None else \
                f"udp:{self._remote[0]}:{self._remote[1]} (listening on {here})"
            raise LinkTimeout(f"no vehicle heartbeat from {where} within {timeout_s:g} s") \
                from None

    def send(self, msg: Any) -> None:
        """Send to the vehicle."""
        self.link.send(msg)

    async def command_long(self, command: int, params: Sequence[float] = (),
                           *, timeout_s: float = 1.0, retries: int = 3) -> int:
        """Send a COMMAND_LONG and return the COMMAND_ACK result (retried on silence)."""
        p = [float(v) for v in params][:7] + [0.0] * (7 - min(len(params), 7))
        for attempt in range(retries):
            msg = mavlink.MAVLink_command_long_message(
                self.target_system, self.target_component, command, attempt, *p)
            waiter = asyncio.create_task(self.wait_message(
                "COMMAND_ACK", timeout_s, lambda m: m.command == command))
            await asyncio.sleep(0)
            self.send(msg)
            try:
                ack = await waiter
            except LinkTimeout:
                continue
            return int(ack.result)
        raise LinkTimeout(f"no COMMAND_ACK for command {command} after {retries} tries"
                          f"{self.silence_hint()}")

    async def join_lockstep(self) -> int:
        """Join the vehicle's lockstep gate (MAV_CMD_BA_GCS_LOCKSTEP 1); returns the ACK result.

        ACCEPTED: from now on every control step waits for this client's answer (sent by
        the client itself after the subscribers of each BA_LOCKSTEP).  DENIED for a vehicle
        in real time, TEMPORARILY_REJECTED while another station is joined (the vehicle
        says why in a STATUSTEXT).  Answering starts before the command goes out, so that
        no turn given right after the ACK is missed.
        """
        self.answering_lockstep = True
        try:
            result = await self.command_long(mavlink.MAV_CMD_BA_GCS_LOCKSTEP, (1.0,))
        except BaseException:
            self.answering_lockstep = False
            raise
        self.answering_lockstep = result == mavlink.MAV_RESULT_ACCEPTED
        return result

    async def leave_lockstep(self) -> int:
        """Leave the vehicle's lockstep gate (MAV_CMD_BA_GCS_LOCKSTEP 0); returns the ACK result.

        The client goes on answering until the vehicle's ACK (a turn given meanwhile is
        not left waiting).
        """
        try:
            return await self.command_long(mavlink.MAV_CMD_BA_GCS_LOCKSTEP, (0.0,))
        finally:
            self.answering_lockstep = False

    async def arm(self, arm: bool = True, *, force: bool = False) -> int:
        """ARM_DISARM (400); returns the ACK result."""
        force_param = FORCE_ARM_DISARM_MAGIC if force else 0.0
        return await self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                       (1.0 if arm else 0.0, force_param))

    def set_attitude_target(self, q: Sequence[float], thrust: float | None = None,
                            time_boot_ms: int = 0) -> None:
        """SET_ATTITUDE_TARGET with the attitude ``q`` (rates ignored; thrust if given)."""
        mask = 1 | 2 | 4 | (0 if thrust is not None else 64)
        self.send(mavlink.MAVLink_set_attitude_target_message(
            time_boot_ms, self.target_system, self.target_component, mask, list(q),
            0.0, 0.0, 0.0, 0.0 if thrust is None else thrust))

    def disturbance(self, torque_nm: Sequence[float], force_n: Sequence[float] = (0, 0, 0), *,
                    duration_s: float, start_time_usec: int = 0, frame: int = 0,
                    time_base: int = mavlink.BA_DISTURBANCE_TIME_BASE_SIMULATION) -> None:
        """Our BA_DISTURBANCE, forwarded by the autopilot to the simulator.

        ``start_time_usec`` counts from ``time_base`` (BA_DISTURBANCE_TIME_BASE): simulated
        time since the simulation start (0: now), or time after the release (0: at it).
        """
        self.send(mavlink.MAVLink_ba_disturbance_message(
            self.target_system, 0, start_time_usec, duration_s, list(torque_nm),
            list(force_n), frame, time_base))
