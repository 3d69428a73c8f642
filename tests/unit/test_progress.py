"""The terminal status line of the gcs tools (issue 12, item 8)."""

from __future__ import annotations

import io
import time
from types import SimpleNamespace

from gcs.progress import Progress, VehicleClock


class Terminal(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def test_the_line_is_rewritten_at_most_once_a_period_and_only_on_a_terminal() -> None:
    term = Terminal()
    progress = Progress(period_s=10.0, stream=term)
    progress.update("one")
    progress.update("two")  # not due
    progress.update("three", force=True)
    progress.done()
    assert term.getvalue() == "\r\x1b[Kone\r\x1b[Kthree\n"
    pipe = io.StringIO()
    quiet = Progress(stream=pipe)
    quiet.update("one", force=True)
    quiet.done()
    assert pipe.getvalue() == ""


def test_the_vehicle_clock_gives_its_time_and_real_time_factor() -> None:
    clock = VehicleClock()
    assert clock.text() == ""
    clock.take(SimpleNamespace())  # no time_boot_ms: ignored
    clock.take(SimpleNamespace(time_boot_ms=10_000))
    assert clock.text() == "vehicle time 10.0 s"
    first = clock.first
    assert first is not None
    clock.first = (first[0] - 2.0, first[1])  # two wall seconds ago
    clock.take(SimpleNamespace(time_boot_ms=90_000))
    text = clock.text()
    assert text.startswith("vehicle time 90.0 s (") and "x real time)" in text
    rate = float(text.split("(")[1].split("x")[0])
    assert 30.0 < rate <= 40.0  # 80 s of vehicle time in about 2 s of wall time
    clock.take(SimpleNamespace(time_boot_ms=500))  # the vehicle restarted
    assert clock.text() == "vehicle time 0.5 s" and time.monotonic() >= clock.last[0]  # type: ignore[index]
