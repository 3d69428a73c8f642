"""The autopilot's Zenoh link: its factory for ``extra_links``, its options, its start-up text.

The link itself is :class:`~mavlink_dialect.zenoh.link.ZenohLink` (key scheme, options and
session node: :mod:`mavlink_dialect.zenoh`).  It streams at PX4's "normal" rates (as the
UDP GCS link: ``autopilot/streams.py``), changed per link by SET_MESSAGE_INTERVAL arriving
over Zenoh; ``--zenoh-streams onboard`` for the "onboard" ones.  With ``--signing-key`` it
signs and checks as the UDP links do, on a link id of its own (2).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from autopilot.streams import LinkKind, StreamTable
from mavlink_dialect.zenoh.keys import DEFAULT_PREFIX
from mavlink_dialect.zenoh.options import ZenohOptions, add_zenoh_options, options_from_args

if TYPE_CHECKING:  # zenoh itself is imported by a --zenoh link only, not by the start-up
    from autopilot.app import Autopilot
    from mavlink_dialect.zenoh.link import ZenohLink


def link_factory(options: ZenohOptions, *, prefix: str = DEFAULT_PREFIX,
                 kind: LinkKind | str = LinkKind.NORMAL
                 ) -> Callable[[Autopilot], Awaitable[tuple[ZenohLink, StreamTable]]]:
    """A factory for ``AutopilotConfig.extra_links``: the autopilot's Zenoh link.

    Stream rates: the defaults of ``kind`` in :mod:`autopilot.streams`, PX4's "normal"
    (as the UDP GCS link) or "onboard" (as the UDP API link), changed per link by
    SET_MESSAGE_INTERVAL arriving on this link.
    """
    from mavlink_dialect.zenoh.link import ZenohLink
    from mavlink_dialect.zenoh.node import ZenohNode

    node = ZenohNode(options, name="zenoh")  # the configuration is checked now
    link_kind = LinkKind(kind)

    async def factory(autopilot: Autopilot) -> tuple[ZenohLink, StreamTable]:
        cfg = autopilot.config
        link = ZenohLink("zenoh", cfg.system_id, cfg.component_id, autopilot.on_gcs_message,
                         node=node, prefix=prefix, signing=autopilot.next_link_signing())
        try:
            await link.open(wait_s=0.5)
        except BaseException:  # the caller never gets the link to close it
            await node.close()
            raise
        return link, StreamTable(link_kind, loop_period_us=round(autopilot.period_s * 1e6))

    return factory


def add_autopilot_options(p: argparse.ArgumentParser) -> None:
    """The autopilot's ``--zenoh*`` options (and the UDP remotes a Zenoh fleet goes without)."""
    g = p.add_argument_group("Zenoh", "MAVLink on Zenoh as well as on UDP (off by default); "
                             "keys <prefix>/<sysid>/<compid>/<MESSAGE>, commands on "
                             "<prefix>/<sysid>/in (docs/zenoh.md)")
    g.add_argument("--zenoh", action="store_true",
                   help="publish telemetry on Zenoh and take commands from it")
    add_zenoh_options(g, prefix_option="--zenoh-prefix")
    g.add_argument("--zenoh-streams", choices=[k.value for k in LinkKind],
                   default=LinkKind.NORMAL.value,
                   help="stream rates of the Zenoh link: PX4's normal (default, as the GCS "
                   "link) or onboard (as the API link)")
    g.add_argument("--no-gcs-remote", action="store_true",
                   help="the GCS UDP link has no default remote (it still answers whoever "
                   "talks to it): for vehicles reached over Zenoh")
    g.add_argument("--no-api-remote", action="store_true",
                   help="the API UDP link has no default remote (it still answers whoever "
                   "talks to it)")


def links_from_args(args: argparse.Namespace) -> list[Callable[[Autopilot], Any]]:
    """``extra_links`` for ``AutopilotConfig`` from the ``--zenoh*`` options (ValueError)."""
    given = [args.zenoh_connect, args.zenoh_listen, args.zenoh_mode, args.zenoh_config]
    if not args.zenoh:
        if any(v is not None for v in given):
            raise ValueError("the --zenoh-* options need --zenoh")
        return []
    return [link_factory(options_from_args(args), prefix=args.zenoh_prefix,
                         kind=args.zenoh_streams)]


def describe_links(autopilot: Autopilot) -> str:
    """``, zenoh fleet/3 (client, connect ...)`` for the start-up line ('' without Zenoh)."""
    made = sys.modules.get("mavlink_dialect.zenoh.link")  # imported by link_factory only
    if made is None:  # no Zenoh link (and zenoh not imported for nothing)
        return ""
    out = ""
    for link in autopilot.gcs_links:
        if isinstance(link, made.ZenohLink):
            out += f", zenoh {link.prefix}/{link.system_id} ({link.node.describe()})"
    return out
