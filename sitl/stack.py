"""Start a simulator and an autopilot as child processes on free ports, and stop them.

Used by ``gcs fly`` and by the integration tests: the children are real processes
talking over real sockets on 127.0.0.1.  Each child prints one line when it listens; the
ports are read from it.  The children are :class:`sitl.processes.Child`:
:meth:`Stack.stop` sends SIGTERM, waits, then kills.  Both are started with
``PR_SET_PDEATHSIG`` (:func:`sitl.processes.spawn`): if this process dies, even by
SIGKILL, they get SIGTERM.  Linux sends it when the thread that started them ends: for
:class:`Stack` the thread running its event loop (``gcs fly``: the main thread); for
:class:`StackThread` its loop thread, which ends only in :meth:`StackThread.close`, after
the children are stopped, or with the whole process.

:meth:`Stack.fork`, called before any event loop runs (``gcs fly``), forks both from this
process instead of spawning them (:mod:`sitl.forked`: the same command lines, output,
signals and exit codes, without two fresh interpreters importing numpy and the bindings);
:meth:`Stack.start` then adopts them.  Everything else (:class:`StackThread`, the tests'
stacks, ``BA_FORK_START=0``) spawns.

``transport="shm"``: the two talk through a shared-memory segment of a name unique to
this process (``sitl serve --shm NAME``, ``autopilot --sim shm:NAME``) instead of TCP:
the same frames, so the same flights, with no system call per lockstep step.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import os
import threading
from collections.abc import Callable, Coroutine, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

from mavlink_dialect.shm_segment import segment_path
from sitl.processes import START_TIMEOUT_S, Child, ChildError, free_tcp_port, free_udp_port, spawn

T = TypeVar("T")
TRANSPORTS = ("tcp", "shm")
"""How the simulator and the autopilot of a :class:`Stack` talk."""
_SEGMENTS = itertools.count()


def unique_shm_name() -> str:
    """A segment name no other stack of this machine uses now (pid and a counter)."""
    return f"ba-stack-{os.getpid()}-{next(_SEGMENTS)}"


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
    transport: str = "tcp"
    """"tcp" (PX4's port 4560, the default) or "shm" (shared memory, :data:`TRANSPORTS`)."""
    shm_name: str | None = None
    """The segment of ``transport="shm"`` (picked at start unless given)."""
    _sim_listened: bool = field(default=False, init=False, repr=False)
    """Our simulator said it listens: a segment of ``shm_name`` is then its own."""
    _forked: tuple[Any, Any, str, list[str]] | None = field(default=None, init=False,
                                                            repr=False)
    """Children forked by :meth:`fork`, adopted by :meth:`start`: the simulator's and the
    autopilot's :class:`sitl.forked.ForkedProcess` (the simulator's None: to be spawned),
    the simulator's listening line and arguments."""

    def __post_init__(self) -> None:
        """Reject an unknown transport."""
        if self.transport not in TRANSPORTS:
            raise ValueError(f"transport must be one of {TRANSPORTS}, got {self.transport!r}")

    async def start(self) -> Stack:
        """Start both children; raises :class:`~sitl.processes.ChildError` when one fails.

        On any failure both children are stopped first.  The simulator's port is picked
        free here, then bound by the simulator: when another process took it in between
        (the simulator says "Address already in use"), the start is tried again.
        """
        for attempt in range(3):
            try:
                return await self._start()
            except ChildError:
                sim = self.sim
                taken = sim is not None and "already in use" in sim.error_text()
                if not taken or attempt == 2:
                    raise
        raise AssertionError("unreachable")

    def _children_args(self) -> tuple[list[str], list[str], str]:
        """The simulator's and the autopilot's ``python`` arguments, and the listening line.

        Picks the simulator's port (or the segment) and the autopilot's API port.
        """
        lock = ["--lockstep"] if self.lockstep else []
        port = free_tcp_port(self.host) if self.transport == "tcp" else 0
        self.api_port = free_udp_port(self.host)
        if self.transport == "shm":
            self.shm_name = self.shm_name or unique_shm_name()
            sim_link = ["--shm", self.shm_name]
            ap_sim, listening = f"shm:{self.shm_name}", r"listening on (shm):(\S+)"
        else:
            sim_link = ["--host", self.host, "--port", str(port)]
            ap_sim, listening = f"tcp:{self.host}:{port}", r"listening on tcp:([\d.]+):(\d+)"
        if self.log_dir is not None:
            logging = ["--log-dir", self.log_dir]
        else:
            logging = [] if "--log-dir" in self.autopilot_args else ["--no-log"]
        sim = ["-m", "sitl", "serve", *sim_link, "--system-id", str(self.system_id), *lock,
               *self.sim_args]
        autopilot = ["-m", "autopilot", "--sim", ap_sim, "--host", self.host, "--gcs-port",
                     str(self.gcs_port), "--gcs-local-port", "0", "--api-port",
                     str(self.api_port), "--api-local-port", "0", "--system-id",
                     str(self.system_id), *lock, *logging, *self.autopilot_args]
        return sim, autopilot, listening

    def fork(self, close_in_child: Sequence[int] = (),
             before_simulator: Callable[[], None] | None = None) -> bool:
        """Fork both children now (:mod:`sitl.forked`), before any event loop runs.

        :meth:`start` then adopts them.  The autopilot is forked once the modules all
        share are imported (:data:`sitl.forked.COMMON_MODULES`) and imports its own while
        this process imports numpy and runs ``before_simulator``; then the simulator is
        forked (it imports its models while this process goes on).  False (nothing
        forked) where fork start is off or cannot be used here
        (:func:`sitl.forked.can_fork`): :meth:`start` spawns them.  ``close_in_child``:
        descriptors of this process the children must not keep.
        """
        from sitl import forked

        if not forked.can_fork():
            return False
        sim, autopilot, listening = self._children_args()
        if not (forked.cmdline_fits(sim) and forked.cmdline_fits(autopilot)):
            return False  # spawned, so that ps and pgrep -f read their whole lines
        self._sim_listened = False
        forked.prepare((*forked.COMMON_MODULES, *forked.OPTIONAL_MODULES))
        first = forked.fork_child(autopilot, close_in_child=close_in_child)
        try:
            forked.prepare(forked.SIMULATOR_SHARED)
            if before_simulator is not None:
                before_simulator()
            second = forked.fork_child(sim, close_in_child=(
                *close_in_child, *first.own_fds)) if forked.single_threaded() else None
        except BaseException:
            first.abandon()
            raise
        self._forked = (second, first, listening, sim)  # a thread appeared: sim spawned
        return True

    def abandon_forked(self) -> None:
        """Give up children :meth:`fork` made that :meth:`start` never adopted (no loop)."""
        forked, self._forked = self._forked, None
        if forked is not None:
            for process in (forked[1], forked[0]):
                if process is not None:
                    process.abandon()

    async def _start(self) -> Stack:
        self._sim_listened = False
        try:
            forked, self._forked = self._forked, None
            if forked is not None:  # forked before the loop ran: its pipes read here
                sim_process, ap_process, listening, sim_args = forked
                try:
                    self.autopilot = await _adopt("autopilot", ap_process)
                    self.sim = await (spawn("simulator", sim_args, die_with_parent=True)
                                      if sim_process is None
                                      else _adopt("simulator", sim_process))
                except BaseException:  # a cancel: neither may be lost unstopped
                    for name, process in (("autopilot", ap_process), ("sim", sim_process)):
                        if process is not None and getattr(self, name) is None:
                            process.abandon()
                    raise
            else:
                # Both children start at once (each process takes ~0.2-0.3 s to import):
                # the simulator's port is picked here, and the autopilot retries its
                # connection until the simulator listens.
                sim_args, ap_args, listening = self._children_args()
                self.sim = await spawn("simulator", sim_args, die_with_parent=True)
                self.autopilot = await spawn("autopilot", ap_args, die_with_parent=True)
            match, _ = await asyncio.gather(
                self.sim.first_line(listening),
                self.autopilot.first_line(r"^autopilot: system"))
            self.sim_port = int(match.group(2)) if self.transport == "tcp" else 0
            self._sim_listened = True
            self.sim.start_draining()
            self.autopilot.start_draining()
        except BaseException:
            await self.stop()
            raise
        return self

    async def stop(self) -> None:
        """Stop the autopilot, then the simulator (and remove a segment it left: killed)."""
        forked, self._forked = self._forked, None
        if forked is not None:  # forked, never started: SIGTERM, as a started child gets
            self.autopilot = await _adopt("autopilot", forked[1])
            self.sim = None if forked[0] is None else await _adopt("simulator", forked[0])
        for child in (self.autopilot, self.sim):
            if child is not None:
                await child.stop()
        # only a segment our own simulator made: one that failed to start ("in use") may
        # have met another simulator's live segment of that name
        if self.transport == "shm" and self.shm_name is not None and self._sim_listened:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(segment_path(self.shm_name))

    async def __aenter__(self) -> Stack:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()


async def _adopt(name: str, process: Any) -> Child:
    """A :class:`~sitl.forked.ForkedProcess` as a :class:`Child`, its pipes read from now."""
    await process.attach()
    child = Child(name, process)
    child.drain(process.stderr)
    return child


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
