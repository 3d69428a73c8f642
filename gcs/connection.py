"""How a ground-station command reaches its vehicle: the link options and the client.

Every command listens where a ground station listens (``--connect udp:HOST:PORT``, default
``udp:127.0.0.1:14550``, QGroundControl's port), takes as its vehicle the first system that
sends a HEARTBEAT from the autopilot component (``--system-id`` to pick one), and from then
on sends a ground-station HEARTBEAT every second, as QGroundControl does.

``--connect udpout:HOST:PORT`` reaches the vehicle without owning a ground-station port,
so that several tools and QGroundControl use one vehicle at once (as QGroundControl and
MAVProxy share a PX4 SITL): the command sends from a port of its own to the vehicle's UDP
port (the autopilot's ``--gcs-local-port``, 18570 as PX4's), heartbeating from the start;
the vehicle answers every ground station it hears (:class:`mavlink_dialect.udp_link.UdpLink`).  With
``--signing-key FILE`` every frame it sends is signed with that key and every unsigned or
badly signed frame it receives is dropped (:mod:`mavlink_dialect.signing`).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any

from gcs.client import GcsClient, LinkTimeout
from gcs.shell import ToolError
from mavlink_dialect import mavlink
from mavlink_dialect.cliargs import UsageError, positive_float_arg, system_id_arg
from mavlink_dialect.constants import AUTOPILOT_COMPONENT_ID
from mavlink_dialect.links import Address, Link, parse_endpoint
from mavlink_dialect.signing import KeyFile

DEFAULT_CONNECT = "udp:127.0.0.1:14550"
DEFAULT_TIMEOUT_S = 10.0
GCS_HEARTBEAT_S = 1.0
_M = mavlink


class VehicleClient(GcsClient):
    """:class:`GcsClient` that can pick its vehicle by system id and tap every message.

    ``want_system``: only a HEARTBEAT from this system (the autopilot component) selects the
    vehicle; once selected, messages from other systems are not delivered to subscribers.
    ``tap(msg)`` sees every message received, before any filtering.
    """

    def __init__(self, local: Address, *, want_system: int | None = None,
                 tap: Callable[[Any], None] | None = None,
                 signing: KeyFile | None = None, remote: Address | None = None) -> None:
        self.want_system = want_system
        self.tap = tap
        self.selected = False
        self._beat: asyncio.Task[None] | None = None
        super().__init__(local, signing=signing, remote=remote)

    async def open(self) -> VehicleClient:
        """Bind the local port; with a remote (``udpout:``), heartbeat to it at once."""
        await super().open()
        if self.link.remote is not None:
            self._start_heartbeats()
        return self

    def _start_heartbeats(self) -> None:
        if self._beat is None:
            self._beat = asyncio.get_running_loop().create_task(self._heartbeats())

    def _on_message(self, msg: Any, link: Link, address: Address | None) -> None:
        if self.tap is not None:
            self.tap(msg)
        source = msg.get_srcSystem()
        if not self.selected:
            if self.want_system is not None and source != self.want_system:
                return
            if msg.get_type() == "HEARTBEAT" \
                    and msg.get_srcComponent() == AUTOPILOT_COMPONENT_ID:
                self.selected = True
                self.vehicle = address
                self.link.remote = address
                self.target_system = source
                self._heartbeat.set()
                self._note_signing(msg)
                self._start_heartbeats()
        elif source != self.target_system:
            return
        self._dispatch(msg, msg.get_type())

    async def _heartbeats(self) -> None:
        while True:
            self.send(_M.MAVLink_heartbeat_message(
                _M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, _M.MAV_STATE_ACTIVE, 3))
            await asyncio.sleep(GCS_HEARTBEAT_S)

    def close(self) -> None:
        """Stop the heartbeats and close the socket."""
        if self._beat is not None:
            self._beat.cancel()
            self._beat = None
        super().close()


def add_link_options(p: argparse.ArgumentParser) -> None:
    """``--connect``, ``--system-id``, ``--timeout`` and ``--signing-key``."""
    p.add_argument("--connect", metavar="URL", default=DEFAULT_CONNECT,
                   help=f"where to listen for the vehicle (default {DEFAULT_CONNECT}), or "
                   "udpout:HOST:PORT to reach it beside other ground stations (the "
                   "autopilot's --gcs-local-port, 18570)")
    p.add_argument("--system-id", type=system_id_arg, metavar="1..255",
                   help="the vehicle's system id (default: the first heard)")
    p.add_argument("--timeout", type=positive_float_arg, default=DEFAULT_TIMEOUT_S,
                   metavar="S", help=f"wait this long for the vehicle (default "
                   f"{DEFAULT_TIMEOUT_S:g} s)")
    add_signing_option(p)


def add_signing_option(p: argparse.ArgumentParser) -> None:
    """``--signing-key FILE``."""
    p.add_argument("--signing-key", metavar="FILE",
                   help="sign every frame with the MAVLink 2 key in FILE and drop unsigned "
                   "ones (the vehicle's key: see gcs signing setup)")


def signing_keys(args: argparse.Namespace) -> KeyFile | None:
    """The key file of ``--signing-key`` (SigningError if it has no key), or None."""
    path = getattr(args, "signing_key", None)
    return None if path is None else KeyFile.load(path, must_exist=True)


def udp_address(url: str, option: str) -> Address:
    """The UDP address of the option ``option``'s ``url`` (UsageError if not ``udp:``)."""
    scheme, address = parse_endpoint(url)
    if scheme != "udp":
        raise UsageError(f"{option} must be a udp: address, got {url!r}")
    return address


def connect_endpoint(url: str) -> tuple[Address, Address | None]:
    """``(local, remote)`` of ``--connect``.

    Listen at ``udp:``/``udpin:``, or send to ``udpout:`` from a free port of our own
    (UsageError for anything else).
    """
    try:
        scheme, address = parse_endpoint(url)
    except ValueError as exc:
        raise UsageError(f"--connect: {exc}") from None
    if scheme == "udpout":
        if address[1] == 0:
            raise UsageError(f"--connect {url!r}: udpout needs the vehicle's port")
        return (address[0], 0), address
    return udp_address(url, "--connect"), None


@contextlib.asynccontextmanager
async def vehicle_link(args: argparse.Namespace, *,
                       tap: Callable[[Any], None] | None = None) -> AsyncIterator[VehicleClient]:
    """Open the link of ``--connect`` and wait for the vehicle's HEARTBEAT."""
    local, remote = connect_endpoint(args.connect)
    client = VehicleClient(local, want_system=args.system_id, tap=tap,
                           signing=signing_keys(args), remote=remote)
    try:
        await client.open()
    except OSError as exc:
        where = f"listen on udp:{local[0]}:{local[1]}" if remote is None \
            else f"open a UDP port to reach udpout:{remote[0]}:{remote[1]}"
        hint = "" if remote is not None else (
            " (another ground station has it? --connect udpout:HOST:18570 reaches the "
            "autopilot beside it)")
        raise ToolError(f"cannot {where}: {exc.strerror or exc}{hint}") from None
    try:
        try:
            await client.wait_heartbeat(args.timeout)
        except LinkTimeout as exc:
            which = f"system {args.system_id}" if args.system_id else "vehicle"
            raise ToolError(str(exc).replace("vehicle", which, 1) + _signing_hint(client)) \
                from None
        try:
            yield client
        except (LinkTimeout, ToolError) as exc:  # unanswered: say why when we know
            hint = client.silence_hint()
            if not hint or hint in str(exc):
                raise
            raise ToolError(f"{exc}{hint}") from None
    finally:
        client.close()


def _signing_hint(client: GcsClient) -> str:
    """Why no heartbeat got through when it is a matter of keys (empty otherwise)."""
    signing = client.link.signing
    if signing is None:
        return ""
    dropped = signing.dropped
    if dropped["unsigned"]:
        return f" ({dropped['unsigned']} unsigned frames dropped: the vehicle does not sign)"
    if dropped["bad_signature"]:
        return (f" ({dropped['bad_signature']} frames signed with another key dropped: "
                "not the vehicle's key)")
    return ""
