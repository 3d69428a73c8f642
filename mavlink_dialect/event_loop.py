"""The event loop every process runs on: :func:`run` (imports nothing of the MAVLink layer).

Light on purpose: ``gcs fly`` starts its children before it loads the bindings and the
codecs, and it runs its event loop from the start.
"""

from __future__ import annotations

import asyncio
import gc
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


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
