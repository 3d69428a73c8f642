"""Child processes: spawn ``python -m ...``, read their output, stop them.

One module for every launcher (:class:`sitl.stack.Stack` for ``gcs fly`` and the tests,
:class:`sitl.fleet.Fleet` for ``sitl fleet``).  A child's stdout and stderr are pipes; the
last lines of both are kept in :attr:`Child.tail` for error messages.  stderr is read from
the start (so an early error message is kept); stdout is read line by line by
:meth:`Child.first_line` until the child says it listens, then drained by
:meth:`Child.start_draining` so that the child never blocks on a full pipe.
:meth:`Child.stop` sends SIGTERM, waits :data:`STOP_TIMEOUT_S`, then SIGKILL.

``spawn(..., die_with_parent=True)`` starts the child with ``PR_SET_PDEATHSIG`` = SIGTERM
(Linux): it is stopped even if this process is killed with SIGKILL, never orphaned.  Linux
sends that signal when the *thread* that forked the child ends, not the process: spawn from
a thread that lives as long as the children (the main thread's event loop, or the loop
thread of :class:`sitl.stack.StackThread`, which stops its children before it ends).

``gcs fly`` forks its children instead (:mod:`sitl.forked`, before its event loop runs):
a :class:`~sitl.forked.ForkedProcess` stands in for the asyncio process in :class:`Child`,
which reads and stops it the same way.

:func:`stop_on_signals` runs a launcher's main coroutine so that SIGTERM, SIGHUP and SIGINT
(:data:`STOP_SIGNALS`) cancel it: its ``finally`` blocks stop the children (SIGTERM, wait,
SIGKILL), then :class:`Stopped` tells the command line which signal it was.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import re
import signal
import socket
import sys
from collections import deque
from collections.abc import Callable, Coroutine, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

STOP_TIMEOUT_S = 5.0
#: After a child exited, its pipes are read up to EOF for at most this long (s).
DRAIN_TIMEOUT_S = 1.0
START_TIMEOUT_S = 30.0
PR_SET_PDEATHSIG = 1
T = TypeVar("T")


#: A stop signal's cancel is repeated this often while the launcher still runs (s): longer
#: than stopping two children takes (2 x (STOP_TIMEOUT_S + DRAIN_TIMEOUT_S)).
RECANCEL_S = 15.0
#: The signals that stop a launcher cleanly (its children first).
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)


class Stopped(Exception):  # noqa: N818 - a stop asked for, not an error
    """The launcher was stopped by a signal, its children stopped first."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        name = signal.Signals(signum).name
        super().__init__("interrupted" if signum == signal.SIGINT else f"stopped by {name}")

    @property
    def exit_code(self) -> int:
        """128 + the signal number, as a shell reports a process killed by it."""
        return 128 + self.signum


async def stop_on_signals(main: Coroutine[Any, Any, T]) -> T:
    """Run ``main``; the first of :data:`STOP_SIGNALS` cancels it, then raises :class:`Stopped`.

    Later signals are ignored while ``main`` unwinds (its ``finally`` blocks stop the
    children), so a second Ctrl-C does not cut that short.  A cancel lost on the way
    (Python 3.11's ``asyncio.wait_for`` returns a result that came with it) is repeated
    every :data:`RECANCEL_S`; if that cuts the stop short, the children still get SIGTERM
    when this process exits (``die_with_parent``).
    """
    loop = asyncio.get_running_loop()
    task = asyncio.ensure_future(main)
    got: list[int] = []

    def on_signal(signum: int) -> None:
        if not got:
            got.append(signum)
            task.cancel()
            loop.call_later(RECANCEL_S, recancel)

    def recancel() -> None:  # a library swallowed the cancel (3.11's wait_for can)
        if not task.done():
            task.cancel()
            loop.call_later(RECANCEL_S, recancel)

    for sig in STOP_SIGNALS:
        loop.add_signal_handler(sig, on_signal, sig)
    try:
        return await task
    except asyncio.CancelledError:
        if got and task.cancelled():
            raise Stopped(got[0]) from None
        raise
    finally:
        for sig in STOP_SIGNALS:
            loop.remove_signal_handler(sig)


class ChildError(RuntimeError):
    """A child process did not start (it exited, or did not say it listens in time)."""


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that is free now (bound and released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free now (bound and released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@dataclass
class Child:
    """One child process with the tail of its output."""

    name: str
    process: asyncio.subprocess.Process
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=40))
    tracebacks: int = 0
    """Lines starting with 'Traceback' it printed so far (crash reports; the tail may not
    keep them)."""
    _drains: list[asyncio.Task[None]] = field(default_factory=list)

    async def first_line(self, pattern: str, timeout_s: float = START_TIMEOUT_S) -> re.Match[str]:
        """Wait for the stdout line matching ``pattern`` (the child's 'listening' line).

        Raises :class:`ChildError` when the child exits first or ``timeout_s`` (s) passes.
        """
        assert self.process.stdout is not None
        regex = re.compile(pattern)

        async def read() -> re.Match[str]:
            assert self.process.stdout is not None
            while True:
                raw = await self.process.stdout.readline()
                if not raw:
                    await asyncio.sleep(0.2)  # let stderr be drained for the message
                    raise ChildError(f"{self.name} exited with code "
                                     f"{self.process.returncode}: {self.error_text()}")
                line = raw.decode(errors="replace").rstrip()
                self._take(line)
                match = regex.search(line)
                if match:
                    return match

        try:
            return await asyncio.wait_for(read(), timeout_s)
        except TimeoutError:
            raise ChildError(f"{self.name} did not start within {timeout_s:g} s: "
                             f"{self.error_text()}") from None

    def drain(self, stream: asyncio.StreamReader | None) -> None:
        """Keep reading ``stream`` (one of the child's pipes) into :attr:`tail` until EOF."""
        if stream is not None:
            self._drains.append(asyncio.create_task(self._read_all(stream)))

    def start_draining(self) -> None:
        """Keep reading the child's stdout so that it never blocks on a full pipe.

        (stderr is drained from the start by :func:`spawn`.)
        """
        self.drain(self.process.stdout)

    async def _read_all(self, stream: asyncio.StreamReader) -> None:
        while True:
            raw = await stream.readline()
            if not raw:
                return
            self._take(raw.decode(errors="replace").rstrip())

    def _take(self, line: str) -> None:
        self.tail.append(line)
        if line.startswith("Traceback"):
            self.tracebacks += 1

    def error_text(self) -> str:
        """The last lines the child printed, on one line."""
        return " | ".join(line for line in self.tail if line) or "(no output)"

    async def stop(self) -> int | None:
        """SIGTERM, then SIGKILL after :data:`STOP_TIMEOUT_S`; returns the exit code."""
        proc = self.process
        if proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
            try:
                await asyncio.wait_for(proc.wait(), STOP_TIMEOUT_S)
            except TimeoutError:
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
                await proc.wait()
        pending = [t for t in self._drains if not t.done()]
        if pending:  # what it printed last is still in the pipes: read up to EOF, briefly
            await asyncio.wait(pending, timeout=DRAIN_TIMEOUT_S)
        for task in self._drains:
            task.cancel()
        return proc.returncode


def _die_with_parent(parent: int) -> Callable[[], None] | None:
    """A ``preexec_fn`` asking Linux to SIGTERM the child when its parent dies."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None

    def preexec() -> None:
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent:  # the parent died before prctl took effect
            os.kill(os.getpid(), signal.SIGTERM)

    return preexec


async def spawn(name: str, args: Sequence[str], *, die_with_parent: bool = False) -> Child:
    """Start ``python ARGS`` with this interpreter; stdout and stderr piped.

    ``die_with_parent``: the child gets SIGTERM when this process dies (Linux).
    """
    process = await asyncio.create_subprocess_exec(
        sys.executable, *args, stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
        preexec_fn=_die_with_parent(os.getpid()) if die_with_parent else None)
    child = Child(name, process)
    child.drain(process.stderr)  # from the start, so that an early error message is kept
    return child
