"""Whether a lockstep link spins for its next answer, from how its last spins went (pure).

Used by both transports' spins: the TCP reply spin (:mod:`mavlink_dialect.reply_spin`) and
the shared-memory link's (:mod:`mavlink_dialect.shm_link`).  A spin pays only when the
answer comes while it looks, on a core nobody else wants.  Outcomes:

- ``CAUGHT``: the answer came during the spin; the misses and the back-off are cleared.
- ``MISSED``: the spin's time was up.
- ``LOST``: a yield of the spin lost the core to another process for a time slice (a
  machine whose cores are all wanted), whatever came meanwhile.

:data:`MISSES` spins in a row that missed or lost close the gate.
A closed gate lets the next answers be waited for without a spin (the event loop's
blocking wait, which the scheduler favours): :data:`SKIPS` of them the first time, twice
as many each time it closes again without a caught answer between, up to
:data:`MAX_SKIPS`; then it tries again.  On a busy machine the spins so die out instead of
handing every other process a time slice per step.
"""

from __future__ import annotations

CAUGHT, MISSED, LOST = "caught", "missed", "lost"

MISSES = 3
"""Spins in a row that timed out before the gate closes."""
SKIPS = 64
"""Answers waited for without a spin the first time the gate closes."""
MAX_SKIPS = 4096
"""The most answers waited for without a spin (the back-off doubles up to it)."""


class SpinGate:
    """Whether to spin for the next answer (see the module docstring)."""

    def __init__(self) -> None:
        self._misses = 0
        self._skips = 0
        self._backoff = SKIPS
        self.caught = 0  # answers caught by a spin
        self.missed = 0  # spins whose time was up
        self.lost = 0  # spins that lost the core to another process
        self.skipped = 0  # answers waited for without a spin

    @property
    def open(self) -> bool:
        """True when the next answer is to be spun for."""
        return self._skips == 0

    def spun(self, outcome: str) -> None:
        """The outcome of one spin: :data:`CAUGHT`, :data:`MISSED` or :data:`LOST`."""
        if outcome == CAUGHT:
            self.caught += 1
            self._misses, self._backoff = 0, SKIPS
            return
        if outcome == LOST:
            self.lost += 1
        else:
            self.missed += 1
        self._misses += 1
        if self._misses < MISSES:
            return
        self._misses, self._skips = 0, self._backoff
        self._backoff = min(2 * self._backoff, MAX_SKIPS)

    def skip(self) -> None:
        """One answer waited for without a spin (the gate was closed)."""
        self.skipped += 1
        self._skips = max(0, self._skips - 1)
