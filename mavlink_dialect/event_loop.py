"""The event loop every process runs on: :func:`run` (imports nothing of the MAVLink layer).

Light on purpose: ``gcs fly`` starts its children before it loads the bindings and the
codecs, and it runs its event loop from the start.  :data:`QUIET_GC`: the real-time loops'
garbage collection between two periods' work (:class:`QuietCollector`).
"""

from __future__ import annotations

import asyncio
import gc
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")

#: While a :class:`QuietCollector` is on, the automatic collector waits this many times
#: longer (a backstop only: the quiet collections come first).
BACKSTOP_FACTOR = 10


class QuietCollector:
    """The collections of CPython's cyclic garbage collector, run when the caller says.

    CPython collects the young generation once 700 more containers have been allocated
    than freed, wherever that happens: in a real-time process, in the middle of a period
    (measured in a fleet of 10: the simulator 2.2 collections a second, up to 0.9 ms with
    cold caches; each autopilot one every 4 s, 0.1-0.6 ms).  While on (:meth:`start`, one
    count per user: the collector is the process's), the automatic threshold is
    :data:`BACKSTOP_FACTOR` times higher and :meth:`collect`, called after a period's work,
    runs the collection the automatic collector would have run by then: the same
    generation, by the same counts and thresholds (``gc.get_threshold()`` at the start;
    a full collection every ``threshold2`` of generation 1, without CPython's condition on
    the long-lived objects, which Python does not expose).  Off, or with the automatic
    collector disabled (``gc.disable()``, a threshold of 0), :meth:`collect` does nothing;
    lockstep never turns it on.
    """

    def __init__(self) -> None:
        self.collections = [0, 0, 0]
        """Collections run by :meth:`collect`, by generation."""
        self._users = 0
        self._thresholds = gc.get_threshold()

    @property
    def on(self) -> bool:
        """True while at least one user has started it."""
        return self._users > 0

    def start(self) -> None:
        """One more user: the automatic threshold goes up (the first one), nothing else."""
        if self._users == 0:
            self._thresholds = gc.get_threshold()
            t0, t1, t2 = self._thresholds
            gc.set_threshold(t0 * BACKSTOP_FACTOR, t1, t2)
        self._users += 1

    def stop(self) -> None:
        """One user less: the last one puts the thresholds back."""
        if self._users == 0:
            return
        self._users -= 1
        if self._users == 0:
            gc.set_threshold(*self._thresholds)

    def collect(self) -> int | None:
        """The collection due now, if any (``gc.isenabled()``); returns its generation."""
        if self._users == 0 or not gc.isenabled():
            return None
        c0, c1, c2 = gc.get_count()
        t0, t1, t2 = self._thresholds
        if t0 == 0 or c0 <= t0:
            return None
        gen = 2 if c2 > t2 else 1 if c1 > t1 else 0
        gc.collect(gen)
        self.collections[gen] += 1
        return gen


QUIET_GC = QuietCollector()
"""The process's :class:`QuietCollector` (the garbage collector is one per process)."""


def run(main: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(main)``, on uvloop where it is installed (less event-loop overhead).

    A TCP round trip between two asyncio processes: about 90 us on uvloop, 130 us on the
    default loop.  What start-up allocated (the generated dialect, the modules) is moved out
    of the garbage collector's view (``gc.freeze``), so that its full collections stay short.
    No full collection first: one costs 13-21 ms at a simulator's start and finds nothing
    (imports make next to no garbage).
    """
    gc.freeze()
    try:
        import uvloop
    except ImportError:
        return asyncio.run(main)
    return uvloop.run(main)
