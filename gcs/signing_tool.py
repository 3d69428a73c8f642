"""``gcs signing setup|remove``: provision a vehicle's MAVLink 2 signing key (SETUP_SIGNING).

``setup --key-file FILE``: the key of FILE (created with a random key, or the SHA-256 of
``--passphrase`` as MAVProxy's ``signing setup``, mode 0600, when it has none) is sent in
a SETUP_SIGNING; a vehicle that already has a key needs the message signed with it
(``--signing-key CURRENT``).  ``remove --signing-key CURRENT``: an all-zero key, signed
with the current one, switches signing off.  Either way the tool waits for the vehicle's
HEARTBEAT to show the change (signed with the new key, or unsigned) and says so; the
vehicle's refusal (its STATUSTEXT) is the error otherwise.
"""

from __future__ import annotations

import argparse
import asyncio
import secrets
from typing import Any

from gcs.connection import VehicleClient, vehicle_link
from gcs.shell import ToolError
from mavlink_dialect import mavlink
from mavlink_dialect.cliargs import UsageError
from mavlink_dialect.signing import (
    ACCEPT,
    KEY_BYTES,
    KeyFile,
    LinkSigning,
    now_timestamp,
    passphrase_key,
)

TRIES = 3
WAIT_S = 2.5  # per try: more than two of the vehicle's 1 Hz heartbeats


def _new_key_file(args: argparse.Namespace) -> KeyFile:
    """The key file of ``--key-file``, given a key now if it has none (written, 0600)."""
    keys = KeyFile.load(args.key_file)
    wanted = passphrase_key(args.passphrase) if args.passphrase else None
    if keys.key is None:
        keys.set_key(wanted or secrets.token_bytes(KEY_BYTES))
        print(f"gcs signing: new key written to {args.key_file}")
    elif wanted is not None and wanted != keys.key:
        raise UsageError(f"{args.key_file} holds another key than --passphrase's")
    return keys


async def _provision(client: VehicleClient, keys: KeyFile | None, timeout_s: float) -> None:
    """Send SETUP_SIGNING (``keys`` None: remove) until a HEARTBEAT shows it took effect."""
    link = client.link
    sender = link.signing  # the current key (or None): what SETUP_SIGNING is signed with
    link.signing = None  # from here every frame is delivered, and checked below
    verify = None if keys is None else LinkSigning(keys)
    done = asyncio.Event()
    refusals: list[str] = []

    def heartbeat(msg: Any) -> None:
        if msg.get_srcComponent() != client.target_component:
            return
        buf = msg.get_msgbuf()
        signed = buf[0] == 0xFD and bool(buf[2] & 0x01)
        if (verify.check(msg) == ACCEPT and signed) if verify is not None else not signed:
            done.set()

    def statustext(msg: Any) -> None:
        if msg.text.startswith("Signing:"):
            refusals.append(msg.text)

    undo = [client.subscribe("HEARTBEAT", heartbeat), client.subscribe("STATUSTEXT", statustext)]
    key = bytes(KEY_BYTES) if keys is None or keys.key is None else keys.key
    msg = mavlink.MAVLink_setup_signing_message(
        client.target_system, client.target_component, key, now_timestamp())
    try:
        for _ in range(TRIES):
            link.send_bytes(link.encode(msg) if sender is None else
                            sender.encode(link.codec, msg))
            try:
                await asyncio.wait_for(done.wait(), min(WAIT_S, timeout_s))
                return
            except TimeoutError:
                continue
    finally:
        for fn in undo:
            fn()
    said = f": the vehicle says {refusals[-1]!r}" if refusals else \
        " (a vehicle that has a key needs --signing-key CURRENT)"
    raise ToolError(f"system {client.target_system} did not take the SETUP_SIGNING{said}")


async def cmd_signing(args: argparse.Namespace) -> int:
    """``gcs signing setup|remove``."""
    if args.action == "remove" and not args.signing_key:
        raise UsageError("gcs signing remove needs --signing-key FILE (the vehicle's key)")
    keys = _new_key_file(args) if args.action == "setup" else None
    async with vehicle_link(args) as client:
        await _provision(client, keys, args.timeout)
        system = client.target_system
    if keys is not None:
        keys.close()
        print(f"gcs signing: system {system} signs with the key of {args.key_file}")
    else:
        print(f"gcs signing: system {system} no longer signs")
    return 0


def add_parser(sub: Any, add_link_options: Any) -> None:
    """``gcs signing setup|remove`` with the link options."""
    p = sub.add_parser("signing", help="provision or remove the vehicle's MAVLink 2 "
                       "signing key (SETUP_SIGNING)")
    actions = p.add_subparsers(dest="action", required=True, parser_class=type(p))
    a = actions.add_parser("setup", help="send the key of --key-file (created if needed)")
    a.add_argument("--key-file", required=True, metavar="FILE",
                   help="the key to provision (created, mode 0600, if missing)")
    a.add_argument("--passphrase", metavar="TEXT",
                   help="a new key file's key: SHA-256 of TEXT (as MAVProxy's signing setup)")
    add_link_options(a)
    a = actions.add_parser("remove", help="switch signing off (needs --signing-key)")
    add_link_options(a)
    p.set_defaults(func=cmd_signing)
