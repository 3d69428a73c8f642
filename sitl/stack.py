"""Start a simulator and an autopilot as child processes on free ports, and stop them.

Used by ``gcs fly`` and by the integration tests: the children are real processes
talking over real sockets on 127.0.0.1.  Each child prints one line when it listens; the
ports are read from it.  :meth:`Stack.stop` sends SIGTERM, waits, then kills.
"""

from __future__ import annotations

import asyncio
import contextlib
import re
import signal
import socket
import sys
import threading
from collections import deque
from collections.abc import Coroutine, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

T = TypeVar("T")
STOP_TIMEOUT_S = 5.0
START_TIMEOUT_S = 30.0


class StackError(RuntimeError):
    """A child process did not start."""


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that is free now (bound and released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@dataclass
class Child:
    """One child process with the tail of its output."""

    name: str
    process: asyncio.subprocess.Process
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=40))
    _drain: list[asyncio.Task[None]] = field(default_factory=list)

    async def first_line(self, pattern: str, timeout_s: float = START_TIMEOUT_S) -> re.Match[str]:
        """Wait for the stdout line matching ``pattern`` (the child's 'listening' line)."""
        assert self.process.stdout is not None
        regex = re.compile(pattern)

        async def read() -> re.Match[str]:
            assert self.process.stdout is not None
            while True:
                raw = await self.process.stdout.readline()
                if not raw:
                    await asyncio.sleep(0.2)  # let stderr be drained for the message
                    raise StackError(f"{self.name} exited with code "
                                     f"{self.process.returncode}: {self.error_text()}")
                line = raw.decode(errors="replace").rstrip()
                self.tail.append(line)
                match = regex.search(line)
                if match:
                    return match

        try:
            return await asyncio.wait_for(read(), timeout_s)
        except TimeoutError:
            raise StackError(f"{self.name} did not start within {timeout_s:g} s: "
                             f"{self.error_text()}") from None

    def start_draining(self) -> None:
        """Keep reading the child's stdout so that it never blocks on a full pipe.

        (stderr is drained from the start by :func:`spawn`.)
        """
        if self.process.stdout is not None:
            self._drain.append(asyncio.create_task(self._read_all(self.process.stdout)))

    async def _read_all(self, stream: asyncio.StreamReader) -> None:
        while True:
            raw = await stream.readline()
            if not raw:
                return
            self.tail.append(raw.decode(errors="replace").rstrip())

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
        for task in self._drain:
            task.cancel()
        return proc.returncode


async def spawn(name: str, args: Sequence[str]) -> Child:
    """Start ``python -m ...`` with this interpreter; stdout and stderr piped."""
    process = await asyncio.create_subprocess_exec(
        sys.executable, *args, stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    child = Child(name, process)
    # stderr drained from the start so that an early error message is kept.
    if process.stderr is not None:
        child._drain.append(asyncio.create_task(child._read_all(process.stderr)))
    return child


@dataclass
class Stack:
    """A simulator and an autopilot, started for one ground station."""

    gcs_port: int
    lockstep: bool = True
    sim_args: Sequence[str] = ()
    autopilot_args: Sequence[str] = ()
    system_id: int = 1
    host: str = "127.0.0.1"
    log_dir: str | None = None
    """Where the autopilot writes its flight log; None: no log (unless in autopilot_args)."""
    sim: Child | None = None
    autopilot: Child | None = None
    sim_port: int = 0
    api_port: int = 0

    async def start(self) -> Stack:
        """Start both children; raises :class:`StackError` (after stopping them) on failure."""
        try:
            lock = ["--lockstep"] if self.lockstep else []
            self.sim = await spawn("simulator", [
                "-m", "sitl", "serve", "--host", self.host, "--port", "0",
                "--system-id", str(self.system_id), *lock, *self.sim_args])
            match = await self.sim.first_line(r"listening on tcp:([\d.]+):(\d+)")
            self.sim_port = int(match.group(2))
            self.sim.start_draining()
            self.api_port = free_udp_port(self.host)
            if self.log_dir is not None:
                logging = ["--log-dir", self.log_dir]
            else:
                logging = [] if "--log-dir" in self.autopilot_args else ["--no-log"]
            self.autopilot = await spawn("autopilot", [
                "-m", "autopilot", "--sim", f"tcp:{self.host}:{self.sim_port}", "--host",
                self.host, "--gcs-port", str(self.gcs_port), "--gcs-local-port", "0",
                "--api-port", str(self.api_port), "--api-local-port", "0",
                "--system-id", str(self.system_id), *lock, *logging, *self.autopilot_args])
            await self.autopilot.first_line(r"^autopilot: system")
            self.autopilot.start_draining()
        except BaseException:
            await self.stop()
            raise
        return self

    async def stop(self) -> None:
        """Stop the autopilot, then the simulator."""
        for child in (self.autopilot, self.sim):
            if child is not None:
                await child.stop()

    async def __aenter__(self) -> Stack:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()


class StackThread:
    """A :class:`Stack` for synchronous code: its event loop runs in a background thread.

    The children's pipes keep draining while the caller blocks (a pymavlink script, a
    MAVProxy session, a test).  ``call`` runs a coroutine on that loop.
    """

    def __init__(self, **stack_kwargs: object) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.stack = Stack(**stack_kwargs)  # type: ignore[arg-type]
        try:
            self.call(self.stack.start(), START_TIMEOUT_S * 2)
        except BaseException:
            self.close()
            raise

    def call(self, coro: Coroutine[Any, Any, T], timeout_s: float) -> T:
        """Run ``coro`` on the stack's loop and wait for its result."""
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def close(self) -> None:
        """Stop the children, then the loop."""
        try:
            self.call(self.stack.stop(), 30.0)
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(10.0)
            self.loop.close()

    def __enter__(self) -> StackThread:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
