"""``gcs router``: a Zenoh router for labs without a ``zenohd`` install.

``zenoh.open`` in mode ``router``, listening on ``tcp/127.0.0.1:7447`` by default (where
every other part of the stack connects), until SIGINT or SIGTERM (or ``--duration``).
Multicast scouting is off unless a ``--zenoh-config`` file turns it on.  The equivalent with
the Zenoh daemon: ``zenohd -l tcp/127.0.0.1:7447`` (see ``docs/zenoh.md``).

It prints ``router: listening on ENDPOINTS`` once the endpoints are bound; a port in use
or a bad endpoint is an error (exit code 1).
"""

from __future__ import annotations

import argparse
import asyncio
import time
from typing import Any

from gcs.shell import ToolError, stop_signals, wait_stop
from mavlink_dialect.cliargs import positive_float_arg
from mavlink_dialect.zenoh.options import (
    DEFAULT_ROUTER_ENDPOINT,
    ZenohError,
    ZenohOptions,
    config_file_arg,
    endpoint_arg,
)


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``router`` on the ``gcs`` subcommands."""
    p = sub.add_parser("router", help="run a Zenoh router (for labs without zenohd)")
    p.add_argument("--listen", type=endpoint_arg, action="append", metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {DEFAULT_ROUTER_ENDPOINT})")
    p.add_argument("--connect", type=endpoint_arg, action="append", metavar="ENDPOINT",
                   help="another router to connect to (repeatable; default none)")
    p.add_argument("--zenoh-config", type=config_file_arg, metavar="FILE",
                   help="Zenoh JSON5 configuration file (replaces the defaults; --listen and "
                   "--connect still apply)")
    p.add_argument("--duration", type=positive_float_arg, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.set_defaults(func=cmd_router)
    return p


def router_options(args: argparse.Namespace) -> ZenohOptions:
    """The router's :class:`ZenohOptions` (mode ``router``)."""
    return ZenohOptions(mode="router", connect=tuple(args.connect or ()),
                        listen=tuple(args.listen or ()), config_file=args.zenoh_config)


async def cmd_router(args: argparse.Namespace) -> int:
    """``router [--listen EP]... [--connect EP]... [--zenoh-config FILE] [--duration S]``."""
    from mavlink_dialect.zenoh.node import open_session  # zenoh: not for the parser

    options = router_options(args)
    options.config("router")  # a bad configuration is a usage error (ValueError, exit 2)
    try:
        session = await open_session(options, "router")
    except ZenohError as exc:
        raise ToolError(str(exc)) from None
    t0 = time.monotonic()
    try:
        print(f"router: listening ({options.describe('router')}), zid {session.zid()}",
              flush=True)
        with stop_signals() as stop:
            await wait_stop(stop, args.duration)
    finally:
        await asyncio.to_thread(session.close)
    print(f"router: stopped after {time.monotonic() - t0:.1f} s", flush=True)
    return 0
