"""MAVLink over Zenoh: the key scheme, the session options, and the autopilot's Zenoh link.

Key scheme (``docs/zenoh.md``), every payload raw MAVLink frames of our dialect:

    <prefix>/<sysid>/<compid>/<MESSAGE_NAME>   one MAVLink 2 frame, published by the vehicle
                                               (e.g. ``fleet/3/1/ATTITUDE_QUATERNION``)
    <prefix>/<sysid>/in                        frames for vehicle <sysid> (one or several whole
                                               frames per sample), handled as from a UDP GCS

so that ``fleet/*/1/ATTITUDE_QUATERNION`` is the attitude of the whole fleet and
``fleet/3/**`` everything of vehicle 3.  The default prefix is ``fleet``.

Defaults, so that the parts find each other with no options: a router listens on
``tcp/127.0.0.1:7447`` (``python -m gcs router`` or ``zenohd -l tcp/127.0.0.1:7447``) and
every other part is a Zenoh *client* connected there; multicast scouting is off (explicit
endpoints only); a client that loses its router retries every 0.1 s to 0.5 s (``connect/retry``)
and its subscriptions and publications resume by themselves.  ``--zenoh-config FILE`` (a
Zenoh JSON5 configuration) replaces those defaults; explicit endpoint options still apply.

Threads: Zenoh calls subscribers on its own threads.  :class:`ZenohNode` never runs user
code there: a sample is appended to a queue and the event loop is woken with
``loop.call_soon_threadsafe`` (once per batch), so every handler runs on the loop thread.
Publishing happens on the loop thread, after the callback that queued it (as
:class:`~mavlink_dialect.links.UdpLink` gathers its datagrams), so a control step never
waits for Zenoh.  Opening a session is done in a worker thread; a client whose router is
not there yet keeps trying every :data:`OPEN_RETRY_S` in the background.

The autopilot's link (:func:`link_factory`, for ``AutopilotConfig.extra_links``) streams at
PX4's "normal" rates (as the UDP GCS link: ``autopilot/streams.py``), changed per link by
SET_MESSAGE_INTERVAL arriving over Zenoh; ``--zenoh-streams onboard`` for the "onboard" ones.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import re
import threading
from collections import deque
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from autopilot.streams import LinkKind, StreamTable
from mavlink_dialect import mavlink
from mavlink_dialect.frames import split_frames
from mavlink_dialect.links import Address, Link, MessageHandler, make_codec

if TYPE_CHECKING:
    from autopilot.app import Autopilot

log = logging.getLogger("zenoh_link")

DEFAULT_PREFIX = "fleet"
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
COMMAND_CHUNK = "in"
OPEN_RETRY_S = 0.5
"""Interval (s) between attempts to open a client session while no router answers."""
RECONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5}
"""``connect/retry``: how fast a client that lost its router tries again."""
MODES = ("client", "peer", "router")
PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe",
                       "serial", "vsock"})
_HOST_PORT_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})
_M = mavlink
_MAGIC_V2, _MAGIC_V1 = 0xFD, 0xFE
SampleHandler = Callable[[str, bytes], None]


class ZenohError(RuntimeError):
    """A Zenoh session could not be opened or configured (one-line text)."""


def zerror_text(exc: BaseException) -> str:
    """The first line of a Zenoh error without its Rust source location."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    text = re.sub(r"\s+at /\S+?\.rs:\d+", "", text).strip()
    return text[:-1] if text.endswith("!.") else text


# ----------------------------------------------------------------------------- key scheme
def telemetry_key(prefix: str, system_id: int, component_id: int, name: str) -> str:
    """``<prefix>/<sysid>/<compid>/<MESSAGE_NAME>``: where one component publishes a message."""
    return f"{prefix}/{system_id}/{component_id}/{name}"


def command_key(prefix: str, system_id: int) -> str:
    """``<prefix>/<sysid>/in``: where frames for vehicle ``system_id`` are published."""
    return f"{prefix}/{system_id}/{COMMAND_CHUNK}"


def fleet_selector(prefix: str, name: str = "*", *, system_id: int | str = "*",
                   component_id: int | str = "*") -> str:
    """Key expression of a message of every vehicle (or one): ``fleet/*/1/HEARTBEAT``..."""
    return f"{prefix}/{system_id}/{component_id}/{name}"


def parse_key(prefix: str, key: str) -> tuple[int, int | None, str] | None:
    """``(sysid, compid, name)`` of a telemetry key, ``(sysid, None, "in")`` of a command key.

    None for a key that is not of the scheme under ``prefix``.
    """
    if not key.startswith(prefix + "/"):
        return None
    parts = key[len(prefix) + 1:].split("/")
    try:
        if len(parts) == 2 and parts[1] == COMMAND_CHUNK:
            return int(parts[0]), None, COMMAND_CHUNK
        if len(parts) == 3:
            return int(parts[0]), int(parts[1]), parts[2]
    except ValueError:
        return None
    return None


def message_name(msg_id: int) -> str:
    """Name of a message id in our dialect (``UNKNOWN_<id>`` if it has none)."""
    cls = _M.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else f"UNKNOWN_{msg_id}"


def frame_header(frame: bytes | bytearray | memoryview) -> tuple[int, int, int] | None:
    """``(sysid, compid, msgid)`` of a MAVLink 2 (or 1) frame, None if it is none."""
    if len(frame) >= 10 and frame[0] == _MAGIC_V2:
        return frame[5], frame[6], frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == _MAGIC_V1:
        return frame[3], frame[4], frame[5]
    return None


# ----------------------------------------------------------------------------- options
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


def open_session(options: ZenohOptions, default_mode: str = "client") -> zenoh.Session:
    """Open a session now (blocking); raises :class:`ZenohError` when it cannot."""
    config = options.config(default_mode)
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        raise ZenohError(f"zenoh ({options.describe(default_mode)}): {zerror_text(exc)}") \
            from None
    _track(session)
    return session


# ----------------------------------------------------------------------------- the node
class _Inbox:
    """Samples handed from Zenoh's threads to the event loop, one wake-up per batch."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.items: deque[tuple[SampleHandler, str, bytes]] = deque()
        self.scheduled = False
        self.closed = False

    def push(self, handler: SampleHandler, key: str, payload: bytes) -> None:
        """Called on a Zenoh thread: queue, and wake the loop if it is not woken yet."""
        if self.closed:
            return
        self.items.append((handler, key, payload))
        if not self.scheduled:
            self.scheduled = True
            try:
                self.loop.call_soon_threadsafe(self.drain)
            except RuntimeError:  # the loop is closed: the process is stopping
                self.closed = True

    def drain(self) -> None:
        """On the loop: run the handler of every queued sample."""
        self.scheduled = False  # before popping: a sample pushed from now on wakes us again
        items = self.items
        while items:
            handler, key, payload = items.popleft()
            try:
                handler(key, payload)
            except Exception:  # a bad handler must not stop the others
                log.exception("zenoh handler failed on %s", key)


class ZenohNode:
    """One Zenoh session used from asyncio: subscriptions handled on the loop, cached publishers.

    :meth:`start` opens the session in a worker thread; when that fails (a client with no
    router yet) it keeps trying in the background every :data:`OPEN_RETRY_S`, and the
    subscriptions made before are declared once it is open.  :meth:`put` drops the sample
    while no session is open (MAVLink is made for lossy links).
    """

    def __init__(self, options: ZenohOptions, *, default_mode: str = "client",
                 name: str = "zenoh", express: bool = True) -> None:
        self.options = options
        self.default_mode = default_mode
        self.name = name
        self.express = express
        self.config = options.config(default_mode)  # ValueError now, not in the background
        self.session: zenoh.Session | None = None
        self.opened = asyncio.Event()
        self.published = 0
        self.received = 0
        self._subs: list[tuple[str, SampleHandler]] = []
        self._declared: list[Any] = []
        self._publishers: dict[str, Any] = {}
        self._inbox: _Inbox | None = None
        self._task: asyncio.Task[None] | None = None

    def describe(self) -> str:
        """The options on one line."""
        return self.options.describe(self.default_mode)

    def subscribe(self, key_expr: str, handler: SampleHandler) -> None:
        """Call ``handler(key, payload)`` on the event loop for every sample on ``key_expr``."""
        self._subs.append((key_expr, handler))
        if self.session is not None:
            self._declare(key_expr, handler)

    def _declare(self, key_expr: str, handler: SampleHandler) -> None:
        inbox = self._inbox
        assert self.session is not None and inbox is not None

        def on_sample(sample: zenoh.Sample) -> None:  # on a Zenoh thread: no user code here
            try:
                self.received += 1
                inbox.push(handler, str(sample.key_expr), sample.payload.to_bytes())
            except Exception:  # never raise into Zenoh
                return

        self._declared.append(self.session.declare_subscriber(key_expr, on_sample))

    async def start(self, *, wait_s: float = 0.0) -> ZenohNode:
        """Start opening the session; wait up to ``wait_s`` for it (it may come later)."""
        loop = asyncio.get_running_loop()
        self._inbox = _Inbox(loop)
        self._task = asyncio.create_task(self._open_loop(), name=f"{self.name}-open")
        if wait_s > 0.0:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.opened.wait(), wait_s)
        return self

    async def _open_loop(self) -> None:
        loop = asyncio.get_running_loop()
        warned = False
        while True:
            fut = loop.run_in_executor(None, zenoh.open, self.config)
            try:
                session = await asyncio.shield(fut)
            except asyncio.CancelledError:
                fut.add_done_callback(_close_if_opened)
                raise
            except zenoh.ZError as exc:
                if not warned:
                    log.warning("%s: cannot open the session yet (%s): %s; retrying every "
                                "%g s", self.name, self.describe(), zerror_text(exc),
                                OPEN_RETRY_S)
                    warned = True
                await asyncio.sleep(OPEN_RETRY_S)
                continue
            break
        self.session = session
        _track(session)
        for key_expr, handler in self._subs:
            self._declare(key_expr, handler)
        self.opened.set()
        if warned:
            log.warning("%s: session open (%s)", self.name, self.describe())

    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key`` (a publisher is declared once per key)."""
        session = self.session
        if session is None:
            return
        pub = self._publishers.get(key)
        if pub is None:
            try:
                pub = self._publishers[key] = session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.DROP,
                    express=self.express)
            except zenoh.ZError as exc:
                log.warning("%s: cannot publish on %s: %s", self.name, key, zerror_text(exc))
                return
        try:
            pub.put(payload)
        except zenoh.ZError:
            return
        self.published += 1

    @property
    def connected(self) -> bool:
        """True when the session is open and has a router or peer."""
        session = self.session
        if session is None or session.is_closed():
            return False
        info = session.info
        return bool(info.routers_zid() or info.peers_zid())

    async def close(self) -> None:
        """Stop opening, undeclare everything and close the session (in a worker thread)."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
            self._task = None
        if self._inbox is not None:
            self._inbox.closed = True
        session, self.session = self.session, None
        self._publishers.clear()
        self._declared.clear()
        if session is not None:
            await asyncio.to_thread(session.close)
            _untrack(session)


def _close_if_opened(fut: asyncio.Future[Any]) -> None:
    if not fut.cancelled() and fut.exception() is None:
        fut.result().close()


_OPEN: dict[int, zenoh.Session] = {}
_exit_hook: list[bool] = []


def _track(session: zenoh.Session) -> None:
    """Close ``session`` at interpreter exit if nobody did.

    A process that exits with a session still holding Python subscriber callbacks hangs
    in the interpreter's shutdown (zenoh-python 1.10) before ``atexit`` handlers run, so
    the hook is registered where ``concurrent.futures`` registers its own: it runs first,
    when the main thread ends (e.g. after a start-up error that skipped the close).
    """
    _OPEN[id(session)] = session
    if not _exit_hook:
        with contextlib.suppress(RuntimeError, AttributeError):  # private API; best effort
            threading._register_atexit(_close_all)  # type: ignore[attr-defined]
            _exit_hook.append(True)


def _untrack(session: zenoh.Session) -> None:
    _OPEN.pop(id(session), None)


def _close_all() -> None:
    for session in list(_OPEN.values()):
        with contextlib.suppress(Exception):
            session.close()
    _OPEN.clear()


# ----------------------------------------------------------------------------- the link
class ZenohLink(Link):
    """The autopilot's Zenoh ground-station link (a :class:`~mavlink_dialect.links.Link`).

    Sends: every frame is published on ``<prefix>/<sysid>/<compid>/<MESSAGE_NAME>`` from
    its own header (so a frame forwarded from another component keeps its key), after the
    current event-loop callback.  Receives: the frames published on
    ``<prefix>/<system_id>/in``, decoded and handed to ``on_message(msg, link, None)`` on
    the event loop.  There is one "peer", the Zenoh network: a reply is published as
    everything else (its key names its sender, its fields its target).
    """

    def __init__(self, name: str, system_id: int, component_id: int,
                 on_message: MessageHandler, *, node: ZenohNode,
                 prefix: str = DEFAULT_PREFIX) -> None:
        super().__init__(name, system_id, component_id)
        self.node = node
        self.prefix = prefix
        self.system_id = system_id
        self._on_message = on_message
        self._parser = make_codec(system_id, component_id)
        self._pending: list[bytes] = []
        self._flush_handle: asyncio.Handle | None = None
        self._keys: dict[tuple[int, int, int], str] = {}

    @property
    def command_key(self) -> str:
        """The key this link takes frames from."""
        return command_key(self.prefix, self.system_id)

    async def open(self, *, wait_s: float = 0.0) -> ZenohLink:
        """Subscribe to the command key and start the session."""
        self.node.subscribe(self.command_key, self._on_sample)
        await self.node.start(wait_s=wait_s)
        return self

    def _on_sample(self, key: str, payload: bytes) -> None:
        for msg in self._parser.parse_buffer(payload) or ():
            if msg.get_type() == "BAD_DATA":
                continue
            self.received += 1
            try:
                self._on_message(msg, self, None)
            except Exception:  # a bad handler must not stop the link
                log.exception("handler failed on %s from %s", msg.get_type(), key)

    def key_of(self, frame: bytes) -> str | None:
        """The telemetry key of a frame (None if it is not one)."""
        header = frame_header(frame)
        if header is None:
            return None
        key = self._keys.get(header)
        if key is None:
            key = self._keys[header] = telemetry_key(self.prefix, header[0], header[1],
                                                     message_name(header[2]))
        return key

    def send_bytes(self, frame: bytes) -> None:
        """Queue one or several frames; they are published after this callback."""
        self._pending.append(frame)
        if self._flush_handle is None:
            self._flush_handle = asyncio.get_running_loop().call_soon(self.flush)

    def flush(self) -> None:
        """Publish the queued frames now, each on its key."""
        if self._flush_handle is not None:
            self._flush_handle.cancel()
            self._flush_handle = None
        pending, self._pending = self._pending, []
        for data in pending:
            for frame in split_frames(data) if len(data) != _single_len(data) else (data,):
                key = self.key_of(frame)
                if key is not None:
                    self.node.put(key, frame)
                    self.sent += 1

    def send_frame_to(self, frame: bytes, address: Address | None) -> None:
        """A reply: published as everything else (after what is queued)."""
        self.send_bytes(frame)

    def send_to(self, msg: Any, address: Address | None) -> None:
        """Encode and publish (there is one peer, the Zenoh network)."""
        self.send(msg)

    @property
    def connected(self) -> bool:
        """True when the session has a router or peer."""
        return self.node.connected

    async def close(self) -> None:
        """Publish what is queued, then close the session."""
        self.flush()
        await self.node.close()


def _single_len(data: bytes) -> int:
    """Length of the first frame of ``data`` by its header (-1 if it has none)."""
    if len(data) >= 3 and data[0] == _MAGIC_V2:
        return 12 + data[1] + (13 if data[2] & 1 else 0)
    if len(data) >= 3 and data[0] == _MAGIC_V1:
        return 8 + data[1]
    return -1


# ----------------------------------------------------------------------------- the autopilot
def link_factory(options: ZenohOptions, *, prefix: str = DEFAULT_PREFIX,
                 kind: LinkKind | str = LinkKind.NORMAL
                 ) -> Callable[[Autopilot], Awaitable[tuple[ZenohLink, StreamTable]]]:
    """A factory for ``AutopilotConfig.extra_links``: the autopilot's Zenoh link.

    Stream rates: the defaults of ``kind`` in :mod:`autopilot.streams`, PX4's "normal"
    (as the UDP GCS link) or "onboard" (as the UDP API link), changed per link by
    SET_MESSAGE_INTERVAL arriving on this link.
    """
    node = ZenohNode(options, name="zenoh")  # the configuration is checked now
    link_kind = LinkKind(kind)

    async def factory(autopilot: Autopilot) -> tuple[ZenohLink, StreamTable]:
        cfg = autopilot.config
        link = ZenohLink("zenoh", cfg.system_id, cfg.component_id, autopilot.on_gcs_message,
                         node=node, prefix=prefix)
        await link.open(wait_s=0.5)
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
    out = ""
    for link in autopilot.gcs_links:
        if isinstance(link, ZenohLink):
            out += f", zenoh {link.prefix}/{link.system_id} ({link.node.describe()})"
    return out
