"""The bounded spin of a stream link waiting for the answer to its write (lockstep).

Over loopback TCP a reader blocked in the event loop costs the writer a wake-up (an
inter-processor interrupt on a VM) and itself the scheduler's latency: a round trip
between two blocked Python processes takes about 80 us on a 2-core VM, between two that
spin under 10 us.  :class:`ReplySpin` is armed by a write that came within
:data:`TIGHT_S` of the previous one (a lockstep exchange: in real time, with writes a
control period apart, a link never spins).  Once the callbacks queued behind the write
have run (one more turn of the loop), it reads the socket without blocking, yielding the
CPU at each turn, until data comes, :attr:`ReplySpin.spin_s` is up or another process took
the CPU (:data:`YIELDED_S`: the wait is then left to the event loop, whose wake-up the
scheduler favours, so a busy machine is not made busier); the bytes go to the link as the
loop would hand them (``on_data``), in order.  A :class:`~mavlink_dialect.spin_gate.SpinGate`
decides from the last spins' outcomes whether the next write is followed by one (misses
in a row or a lost core close it, for longer each time).  Only the loop's other
callbacks wait on a spin, for at most ``spin_s``; a process with several links open (a
fleet's simulator) does not spin.

``BA_TCP_SPIN_US`` (:data:`SPIN_ENV`) sets the default length in microseconds, 0 turns
the spin off (the old path, for a side-by-side benchmark).
"""

from __future__ import annotations

import asyncio
import math
import os
import sys
import time
from collections.abc import Callable

from mavlink_dialect.spin_gate import CAUGHT, LOST, MISSED, SpinGate

#: The environment variable that sets the spin's default length in microseconds (0: off).
SPIN_ENV = "BA_TCP_SPIN_US"
#: The spin's default length (s): a lockstep answer over loopback comes well within it.
DEFAULT_SPIN_S = 0.001
#: A write this long (s) after the previous one is not followed by a spin: the exchange is
#: paced by a clock (real time, a held vehicle), not by the answers.
TIGHT_S = 0.002
#: A turn of the spin longer than this (s) means another process used the CPU it yielded
#: for longer than a ground station's wake-up takes: a time slice of a busy machine.
YIELDED_S = 200e-6
#: Bytes one read of the spin takes at most (the rest is read by the loop).
READ_BYTES = 65536
_YIELD: Callable[[], None] = getattr(os, "sched_yield", lambda: None)  # not on every OS


def spin_from_env(text: str | None) -> float:
    """The spin's length (s) from :data:`SPIN_ENV`'s value; a bad value is said and ignored."""
    if text is None or not text.strip():
        return DEFAULT_SPIN_S
    try:
        us = float(text)
    except ValueError:
        us = -1.0
    if not 0.0 <= us <= 100_000.0:  # False for NaN
        print(f"{SPIN_ENV}={text!r} ignored: expected microseconds 0..100000 (0: no spin)",
              file=sys.stderr)
        return DEFAULT_SPIN_S
    return us * 1e-6


#: The default length of a spin (s), :data:`SPIN_ENV` or :data:`DEFAULT_SPIN_S`.
SPIN_S = spin_from_env(os.environ.get(SPIN_ENV))


class ReplySpin:
    """Spin-read a non-blocking socket ``fd`` after a write (see the module docstring).

    Only a process with one open spin spins: a server of several links (a fleet's
    simulator) must not wait on one peer while the others' answers queue.
    """

    open_spins = 0
    """Spins created and not closed in this process."""

    def __init__(self, loop: asyncio.AbstractEventLoop, fd: int, on_data: Callable[[bytes], None],
                 alive: Callable[[], bool], spin_s: float = SPIN_S) -> None:
        self.spin_s = spin_s
        self._loop = loop
        self._fd = fd
        self._on_data = on_data
        self._alive = alive
        self._armed = False
        self._again = False  # a write since the spin was armed: it waits behind that one too
        self._last_write = -math.inf  # perf_counter() of the last write
        self.gate = SpinGate()
        self._open = True
        ReplySpin.open_spins += 1
        self.stats = {"hits": 0, "misses": 0, "yielded": 0, "skipped": 0, "spin_s": 0.0}
        """Spins that read the answer, that timed out, that left the CPU to another
        process, writes not followed by a spin after misses in a row, seconds spinning."""

    @staticmethod
    def usable(fd: int) -> bool:
        """True for a non-blocking descriptor (a read of it never blocks the loop)."""
        try:
            return fd >= 0 and not os.get_blocking(fd)
        except OSError:
            return False

    def close(self) -> None:
        """The link closed: this spin no longer counts (nor spins)."""
        if self._open:
            self._open = False
            ReplySpin.open_spins -= 1

    def arm(self) -> None:
        """A write went out: spin for its answer once the loop's queued callbacks ran."""
        now = time.perf_counter()
        apart, self._last_write = now - self._last_write, now
        if self._armed:
            self._again = True
            return
        if self.spin_s <= 0.0 or apart > TIGHT_S or ReplySpin.open_spins != 1:
            return  # not a lockstep exchange, or not the process's only one
        if not self.gate.open:
            self.gate.skip()
            self.stats["skipped"] += 1
            return
        self._armed = True
        self._loop.call_soon(self._after)

    def _after(self) -> None:
        self._loop.call_soon(self._spin)  # behind what the write's callback queued

    def _spin(self) -> None:
        if self._again:  # the loop read an answer first: wait behind that write's work too
            self._again = False
            self._loop.call_soon(self._after)
            return
        self._armed = False
        if not self._open or not self._alive():
            return
        stats, fd, read, yield_cpu = self.stats, self._fd, os.read, _YIELD
        clock = time.perf_counter
        start = last = clock()
        deadline = start + self.spin_s
        while True:
            try:
                data = read(fd, READ_BYTES)
                break
            except BlockingIOError:
                yield_cpu()  # a process runnable on this CPU runs first
                now = clock()
                if now - last > YIELDED_S:  # one did: the CPU is wanted, wait in the loop
                    stats["yielded"] += 1
                    self._missed(now - start, LOST)
                    return
                if now > deadline:
                    stats["misses"] += 1
                    self._missed(now - start, MISSED)
                    return
                last = now
            except OSError:  # a reset connection: the transport sees and reports it
                return
        stats["spin_s"] += clock() - start
        if not data:  # the peer closed: left to the transport, which reads the end too
            return
        stats["hits"] += 1
        self.gate.spun(CAUGHT)
        self._on_data(data)

    def _missed(self, spun_s: float, outcome: str) -> None:
        """A spin that saw nothing (its time up, or the core lost): told to the gate."""
        self.stats["spin_s"] += spun_s
        self.gate.spun(outcome)
