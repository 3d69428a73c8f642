"""How to join the Zenoh network: :class:`ZenohOptions` and the ``--zenoh-*`` options.

Defaults, so that the parts find each other with no options: a router listens on
``tcp/127.0.0.1:7447`` (``python -m gcs router`` or ``zenohd -l tcp/127.0.0.1:7447``) and
every other part is a Zenoh *client* connected there; multicast scouting is off (explicit
endpoints only); a client that loses its router retries every 0.1 s to 0.5 s (``connect/retry``)
and its subscriptions and publications resume by themselves.  ``--zenoh-config FILE`` (a
Zenoh JSON5 configuration) replaces those defaults; explicit endpoint options still apply.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from mavlink_dialect.zenoh.keys import DEFAULT_PREFIX

if TYPE_CHECKING:  # imported where a configuration is built or checked: not by the parsers
    import zenoh

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
RECONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5}
"""``connect/retry``: how fast a client that lost its router tries again."""
MODES = ("client", "peer", "router")
PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe",
                       "serial", "vsock"})
_HOST_PORT_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})


class ZenohError(RuntimeError):
    """A Zenoh session could not be opened or configured (one-line text)."""


def zerror_text(exc: BaseException) -> str:
    """The first line of a Zenoh error without its Rust source location."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    text = re.sub(r"\s+at /\S+?\.rs:\d+", "", text).strip()
    return text[:-1] if text.endswith("!.") else text


@dataclass(frozen=True, slots=True)
class ZenohOptions:
    """How to join the Zenoh network: mode, endpoints, or a Zenoh configuration file.

    Without a file: ``mode`` defaults to ``default_mode`` of :meth:`config`, a client or
    peer given no endpoint at all connects to :data:`DEFAULT_ROUTER_ENDPOINT`, a router
    listens there unless ``listen`` is given, multicast scouting is off and
    :data:`RECONNECT_RETRY` applies.  With a file, the file decides everything except what
    is given here explicitly (mode, connect, listen).
    """

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None

    def effective_mode(self, default_mode: str = "client") -> str:
        """The mode the session will have."""
        if self.mode is not None:
            return self.mode
        if self.config_file is not None:
            with contextlib.suppress(Exception):
                mode = json.loads(_load_file(self.config_file).get_json("mode"))
                if mode in MODES:
                    return str(mode)
            return "peer"  # Zenoh's own default
        return default_mode

    def config(self, default_mode: str = "client") -> zenoh.Config:
        """The Zenoh configuration; raises ValueError with a readable one-line message."""
        import zenoh

        mode = self.effective_mode(default_mode)
        try:
            if self.config_file is not None:
                cfg = _load_file(self.config_file)
            else:
                cfg = zenoh.Config()
                cfg.insert_json5("scouting/multicast/enabled", "false")
                if mode != "router":
                    cfg.insert_json5("connect/retry", json.dumps(RECONNECT_RETRY))
            if self.mode is not None or self.config_file is None:
                cfg.insert_json5("mode", json.dumps(mode))
            connect = self._connect(mode)
            if connect:
                cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
            listen = self.listen
            if not listen and self.config_file is None and mode == "router":
                listen = (DEFAULT_ROUTER_ENDPOINT,)
            if listen:
                cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
        except zenoh.ZError as exc:
            raise ValueError(f"zenoh configuration: {zerror_text(exc)}") from None
        return cfg

    def _connect(self, mode: str) -> tuple[str, ...]:
        """The connect endpoints: the default router's for a client or peer given none."""
        if self.connect or self.config_file is not None or mode == "router" or self.listen:
            return self.connect
        return (DEFAULT_ROUTER_ENDPOINT,)

    def describe(self, default_mode: str = "client") -> str:
        """One line for the start-up message, e.g. ``client, connect tcp/127.0.0.1:7447``."""
        mode = self.effective_mode(default_mode)
        parts = [mode]
        connect = self._connect(mode)
        listen = self.listen or ((DEFAULT_ROUTER_ENDPOINT,) if self.config_file is None
                                 and mode == "router" else ())
        if connect:
            parts.append("connect " + ",".join(connect))
        if listen:
            parts.append("listen " + ",".join(listen))
        if self.config_file is not None:
            parts.append(f"config {self.config_file}")
        return ", ".join(parts)


def _load_file(path: Path) -> zenoh.Config:
    import zenoh

    if not Path(path).is_file():
        raise ValueError(f"zenoh configuration file not found: {path}")
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ValueError(f"zenoh configuration {path}: {zerror_text(exc)}") from None


def endpoint_arg(text: str) -> str:
    """Argparse type: a Zenoh endpoint such as ``tcp/127.0.0.1:7447``."""
    proto, sep, address = text.partition("/")
    if not sep or not address or proto not in PROTOCOLS:
        raise argparse.ArgumentTypeError(
            f"bad zenoh endpoint {text!r}: expected PROTOCOL/ADDRESS, e.g. "
            f"{DEFAULT_ROUTER_ENDPOINT} (protocols: {', '.join(sorted(PROTOCOLS))})")
    import zenoh

    if proto in _HOST_PORT_PROTOCOLS:
        hostport = re.split(r"[?#]", address, maxsplit=1)[0]
        host, _, port = hostport.rpartition(":")
        if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise argparse.ArgumentTypeError(
                f"bad zenoh endpoint {text!r}: expected {proto}/HOST:PORT")
    try:
        zenoh.Config().insert_json5("connect/endpoints", json.dumps([text]))
    except zenoh.ZError as exc:
        raise argparse.ArgumentTypeError(
            f"bad zenoh endpoint {text!r}: {zerror_text(exc)}") from None
    return text


def prefix_arg(text: str) -> str:
    """Argparse type: a key prefix without wildcards, e.g. ``fleet`` or ``lab/fleet``."""
    if not text or text.startswith("/") or text.endswith("/") or "//" in text \
            or any(c in text for c in "*$?#"):
        raise argparse.ArgumentTypeError(
            f"bad key prefix {text!r}: non-empty chunks separated by '/', no wildcards")
    import zenoh

    try:
        zenoh.KeyExpr(text)
    except zenoh.ZError as exc:
        raise argparse.ArgumentTypeError(f"bad key prefix {text!r}: {zerror_text(exc)}") from None
    return text


def config_file_arg(text: str) -> Path:
    """Argparse type: a readable Zenoh JSON5 configuration file."""
    path = Path(text)
    try:
        _load_file(path)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return path


def add_zenoh_options(p: argparse._ActionsContainer, *, prefix_option: str = "--prefix",
                      modes: Sequence[str] = ("client", "peer")) -> None:
    """The options of every Zenoh tool: endpoints, mode, configuration file, key prefix.

    ``--zenoh-connect``, ``--zenoh-listen``, ``--zenoh-mode``, ``--zenoh-config`` and
    ``prefix_option`` (stored as ``zenoh_prefix``).
    """
    p.add_argument("--zenoh-connect", type=endpoint_arg, action="append", metavar="ENDPOINT",
                   help=f"Zenoh endpoint to connect to (repeatable; default "
                   f"{DEFAULT_ROUTER_ENDPOINT})")
    p.add_argument("--zenoh-listen", type=endpoint_arg, action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable; default none for a client)")
    p.add_argument("--zenoh-mode", choices=list(modes),
                   help=f"Zenoh mode ({'/'.join(modes)}; default client)")
    p.add_argument("--zenoh-config", type=config_file_arg, metavar="FILE",
                   help="Zenoh JSON5 configuration file (replaces the defaults above; explicit "
                   "endpoint and mode options still apply)")
    p.add_argument(prefix_option, type=prefix_arg, default=DEFAULT_PREFIX, metavar="PREFIX",
                   dest="zenoh_prefix",
                   help=f"key prefix: <prefix>/<sysid>/<compid>/<MESSAGE> (default "
                   f"{DEFAULT_PREFIX})")


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    """:class:`ZenohOptions` of the options added by :func:`add_zenoh_options`."""
    return ZenohOptions(mode=args.zenoh_mode, connect=tuple(args.zenoh_connect or ()),
                        listen=tuple(args.zenoh_listen or ()), config_file=args.zenoh_config)


def zenoh_child_args(options: ZenohOptions) -> list[str]:
    """Command-line options giving ``options`` to a child process (autopilot, bridge...)."""
    out: list[str] = []
    if options.mode is not None:
        out += ["--zenoh-mode", options.mode]
    for ep in options.connect:
        out += ["--zenoh-connect", ep]
    for ep in options.listen:
        out += ["--zenoh-listen", ep]
    if options.config_file is not None:
        out += ["--zenoh-config", str(options.config_file)]
    return out
