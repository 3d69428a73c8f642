"""``gcs bridge``: a whole Zenoh fleet as one ordinary MAVLink UDP link.

For an unmodified QGroundControl, MAVProxy or MAVSDK: every vehicle's frames, as published
on ``<prefix>/<sysid>/<compid>/<MESSAGE>``, are forwarded unchanged (same system id, same
sequence numbers) to the UDP side; every frame from the UDP side goes to
``<prefix>/<target_system>/in`` (the message's ``target_system``; a message without one,
or with 0, goes to every vehicle seen so far).  The UDP side is the autopilot's own
:class:`~mavlink_dialect.udp_link.UdpLink`: it sends to ``--remote`` (QGroundControl's
``udp:127.0.0.1:14550`` by default) and to whoever talked to it in the last 10 s, so a
ground station listening elsewhere is answered where it listens; frames that arrive in one
event-loop callback leave together in one datagram.

Telemetry is not decoded on the way (the sysid is read from the key); frames from the UDP
side are parsed once, for their target.  Zenoh samples are handed to the event loop in
batches (:class:`~mavlink_dialect.zenoh.node.ZenohNode`).
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING, Any

from gcs.connection import udp_address
from gcs.shell import ToolError, stop_signals, wait_stop
from mavlink_dialect.cliargs import positive_float_arg
from mavlink_dialect.links import Address, Link
from mavlink_dialect.udp_link import UdpLink
from mavlink_dialect.zenoh.keys import command_key, fleet_selector
from mavlink_dialect.zenoh.options import ZenohOptions, add_zenoh_options, options_from_args

if TYPE_CHECKING:  # zenoh is imported by the bridge's run, not by the parser (gcs --help)
    from mavlink_dialect.zenoh.node import ZenohNode

DEFAULT_REMOTE = "udp:127.0.0.1:14550"
DEFAULT_LOCAL = "udp:127.0.0.1:0"


class Bridge:
    """Zenoh fleet <-> one UDP MAVLink link."""

    def __init__(self, node: ZenohNode, prefix: str, *, local: Address,
                 remote: Address | None) -> None:
        self.node = node
        self.prefix = prefix
        self.udp = UdpLink("bridge", 0, 0, self._from_udp, local=local, remote=remote)
        self.vehicles: set[int] = set()
        self.to_udp = 0
        self.to_zenoh = 0
        self._skip = len(prefix) + 1

    async def start(self, *, wait_s: float = 0.0) -> Bridge:
        """Bind the UDP port, subscribe to the fleet's telemetry, start the session."""
        await self.udp.open()
        self.node.subscribe(fleet_selector(self.prefix), self._from_zenoh)
        await self.node.start(wait_s=wait_s)
        return self

    def _from_zenoh(self, key: str, frame: bytes) -> None:
        sysid = key[self._skip:key.find("/", self._skip)]
        if sysid.isdigit():
            self.vehicles.add(int(sysid))
        self.udp.send_bytes(frame)
        self.to_udp += 1

    def _from_udp(self, msg: Any, link: Link, address: Address | None) -> None:
        frame = bytes(msg.get_msgbuf())
        target = getattr(msg, "target_system", 0)
        targets = [target] if isinstance(target, int) and target > 0 else sorted(self.vehicles)
        for sysid in targets:
            self.node.put(command_key(self.prefix, sysid), frame)
            self.to_zenoh += 1

    async def close(self) -> None:
        """Close the UDP socket and the session."""
        self.udp.close()
        await self.node.close()


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``bridge`` on the ``gcs`` subcommands."""
    p = sub.add_parser("bridge", help="expose a Zenoh fleet as one MAVLink UDP link "
                       "(for QGroundControl, MAVProxy, MAVSDK)")
    add_zenoh_options(p)
    p.add_argument("--remote", default=DEFAULT_REMOTE, metavar="URL",
                   help=f"where the UDP side sends (default {DEFAULT_REMOTE}, QGroundControl's"
                   " port); it also answers whoever talks to it")
    p.add_argument("--no-remote", action="store_true",
                   help="no default remote: only answer whoever talks to the UDP side")
    p.add_argument("--local", default=DEFAULT_LOCAL, metavar="URL",
                   help="local UDP address (default udp:127.0.0.1:0: any free port, printed)")
    p.add_argument("--duration", type=positive_float_arg, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.set_defaults(func=cmd_bridge)
    return p


async def cmd_bridge(args: argparse.Namespace) -> int:
    """``bridge [zenoh options] [--remote URL | --no-remote] [--local URL] [--duration S]``."""
    local = udp_address(args.local, "--local")
    remote = None if args.no_remote else udp_address(args.remote, "--remote")
    from mavlink_dialect.zenoh.node import ZenohNode

    options: ZenohOptions = options_from_args(args)
    bridge = Bridge(ZenohNode(options, name="bridge"), args.zenoh_prefix, local=local,
                    remote=remote)
    try:
        await bridge.start(wait_s=1.0)
    except OSError as exc:
        raise ToolError(f"cannot bind udp:{local[0]}:{local[1]}: {exc.strerror or exc}") from None
    t0 = time.monotonic()
    try:
        host, port = bridge.udp.local
        to = "none" if remote is None else f"{remote[0]}:{remote[1]}"
        print(f"bridge: zenoh {args.zenoh_prefix}/* ({bridge.node.describe()}) <-> udp "
              f"{host}:{port} -> {to}", flush=True)
        with stop_signals() as stop:
            await wait_stop(stop, args.duration)
    finally:
        await bridge.close()
    print(f"bridge: {bridge.to_udp} frames to udp, {bridge.to_zenoh} to zenoh in "
          f"{time.monotonic() - t0:.1f} s; vehicles {sorted(bridge.vehicles)}", flush=True)
    return 0
