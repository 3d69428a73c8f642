"""One Zenoh session used from asyncio: :class:`ZenohNode`, which owns and closes it.

Threads: Zenoh calls subscribers on its own threads.  :class:`ZenohNode` never runs user
code there: a sample is appended to a queue and the event loop is woken with
``loop.call_soon_threadsafe`` (once per batch), so every handler runs on the loop thread.
Opening a session is done in a worker thread; a client whose router is not there yet keeps
trying every :data:`OPEN_RETRY_S` in the background.

Closing: a process that exits with a session still holding Python subscriber callbacks
hangs in the interpreter's shutdown (zenoh-python 1.10).  So whoever opens a session
closes it, on every path out: :meth:`ZenohNode.close` (or ``async with ZenohNode(...)``)
and the session of :func:`open_session` in the caller's ``finally``; a session whose
opening is abandoned (the task cancelled while a worker thread opens it) is closed as soon
as it is open.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import deque
from collections.abc import Callable
from types import TracebackType
from typing import Any

import zenoh

from mavlink_dialect.zenoh.options import ZenohError, ZenohOptions, zerror_text

log = logging.getLogger("mavlink_dialect.zenoh")

OPEN_RETRY_S = 0.5
"""Interval (s) between attempts to open a client session while no router answers."""
SampleHandler = Callable[[str, bytes], None]


async def open_session(options: ZenohOptions, default_mode: str = "client") -> zenoh.Session:
    """Open a session in a worker thread; raises :class:`ZenohError` when it cannot.

    The caller owns the session and closes it.  If the caller is cancelled meanwhile, the
    session is closed as soon as it is open.
    """
    config = options.config(default_mode)
    try:
        return await _open_in_worker(config)
    except zenoh.ZError as exc:
        raise ZenohError(f"zenoh ({options.describe(default_mode)}): {zerror_text(exc)}") \
            from None


async def _open_in_worker(config: zenoh.Config) -> zenoh.Session:
    """``zenoh.open(config)`` in a worker thread; closed once open if the wait is cancelled."""
    fut = asyncio.get_running_loop().run_in_executor(None, zenoh.open, config)
    try:
        return await asyncio.shield(fut)
    except asyncio.CancelledError:
        fut.add_done_callback(_close_if_opened)
        raise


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
        warned = False
        while True:
            try:
                session = await _open_in_worker(self.config)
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

    async def __aenter__(self) -> ZenohNode:
        """``async with ZenohNode(...) as node``: the node is closed on the way out."""
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None,
                        exc: BaseException | None, tb: TracebackType | None) -> None:
        """Close the node (whatever ended the block)."""
        await self.close()


def _close_if_opened(fut: asyncio.Future[Any]) -> None:
    if not fut.cancelled() and fut.exception() is None:
        fut.result().close()
