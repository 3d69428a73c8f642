"""A ground-station link fails alone (issue 10, item 1): its send errors never reach the step.

The autopilot's real wiring (:class:`autopilot.app.Autopilot`, not started: no sockets)
with three transports that are test doubles of sockets (subclasses of the project's
:class:`~mavlink_dialect.links.Link`): one that works and keeps what it is given, one whose
batches fail when they leave (an OSError of ``sendto``, after the control step), and one
that raises as a frame is handed to it (a Zenoh session that died).
"""

from __future__ import annotations

import asyncio
import errno
from typing import Any

from airframe.vehicle import load_vehicle
from autopilot.app import Autopilot, AutopilotConfig
from autopilot.clock import SampleClock
from autopilot.state import Sample
from autopilot.streams import LinkKind, StreamTable
from mavlink_dialect import mavlink
from mavlink_dialect.links import BatchedLink, Link, make_codec
from mavlink_dialect.statustext import StatusTextAssembler

VEHICLE = load_vehicle()
PERIOD_US = round(VEHICLE.control_period_s * 1e6)


class KeptLink(BatchedLink):
    """A transport that works: every batch is kept."""

    def __init__(self, name: str) -> None:
        super().__init__(name, 1, 1)
        self.batches: list[list[bytes]] = []

    def send_batch(self, frames: list[bytes]) -> None:
        self.batches.append(frames)

    @property
    def connected(self) -> bool:
        return True

    def messages(self) -> list[Any]:
        codec = make_codec(255, 190)
        return [m for b in self.batches for f in b for m in codec.parse_buffer(f) or ()]


class UnreachableLink(KeptLink):
    """A datagram transport whose every send fails (the ground station's network is gone)."""

    def send_batch(self, frames: list[bytes]) -> None:
        self.tries = getattr(self, "tries", 0) + 1
        raise OSError(errno.ENETUNREACH, "Network is unreachable")


class DeadSessionLink(Link):
    """A transport that raises as soon as a frame is handed to it."""

    def __init__(self, name: str) -> None:
        super().__init__(name, 1, 1)
        self.tries = 0

    def send_bytes(self, frame: bytes) -> None:
        self.tries += 1
        raise RuntimeError("session closed")

    @property
    def connected(self) -> bool:
        return True


def texts_of(messages: list[Any]) -> list[str]:
    assembler = StatusTextAssembler()
    out = []
    for m in messages:
        if m.get_type() == "STATUSTEXT" and (got := assembler.add(m)) is not None:
            out.append(got[1])
    return out


async def test_a_failing_link_never_reaches_the_control_step() -> None:
    autopilot = Autopilot(AutopilotConfig(vehicle=VEHICLE, lockstep=True))
    links = [KeptLink("gcs"), UnreachableLink("api"), DeadSessionLink("zenoh")]
    for link in links:
        autopilot.ground.add(link, StreamTable(LinkKind.NORMAL, loop_period_us=PERIOD_US))
    clock = autopilot.clock
    assert isinstance(clock, SampleClock)
    steps = 200
    for k in range(1, steps + 1):
        clock.set_us(k * PERIOD_US)
        autopilot.core.state.sample = Sample((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                             k * PERIOD_US, k * PERIOD_US)
        autopilot.control_step()  # must not raise
        await asyncio.sleep(0)  # the batches leave after the step, as in the process
    await asyncio.sleep(0)
    autopilot.ground.statustext(mavlink.MAV_SEVERITY_INFO, "still here")
    await asyncio.sleep(0)

    assert autopilot.core.timing.count == steps - 1
    good, unreachable, dead = links
    kinds = {m.get_type() for m in good.messages()}
    assert {"HEARTBEAT", "ATTITUDE_QUATERNION", "STATUSTEXT"} <= kinds, kinds
    texts = texts_of(good.messages())
    about_api = [t for t in texts if t.startswith("link api: send failed")]
    about_zenoh = [t for t in texts if t.startswith("link zenoh: send failed")]
    assert len(about_api) == 1 and "Network is unreachable" in about_api[0], texts
    assert len(about_zenoh) == 1 and "session closed" in about_zenoh[0], texts
    assert texts[-1] == "still here", texts
    # the failed links are still tried (a transport that recovers carries messages again)
    assert unreachable.tries > 1 and dead.tries > 1
    failures = [g.failure for g in autopilot.ground.links]
    assert failures[0] is None and failures[1] and failures[2], failures


async def test_a_reply_on_a_failing_link_is_dropped_and_said_once() -> None:
    autopilot = Autopilot(AutopilotConfig(vehicle=VEHICLE, lockstep=True))
    good, dead = KeptLink("gcs"), DeadSessionLink("zenoh")
    for link in (good, dead):
        autopilot.ground.add(link, StreamTable(LinkKind.NORMAL, loop_period_us=PERIOD_US))
    heartbeat = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    for _ in range(3):
        autopilot.ground.reply(heartbeat, dead, None)  # must not raise
    await asyncio.sleep(0)
    await asyncio.sleep(0)
    texts = texts_of(good.messages())
    assert [t for t in texts if "link zenoh" in t] == [
        "link zenoh: send failed (RuntimeError: session closed); the other links go on"]


async def _sent_at_the_next_turn(link: KeptLink, frame: bytes) -> bool:
    link.send_bytes(frame)
    for _ in range(3):
        await asyncio.sleep(0)
    return [frame] in link.batches


def test_a_frame_sent_from_a_second_thread_leaves_on_that_threads_loop() -> None:
    """A batch leaves on the caller's running loop, not the one the link first sent on
    (a loop kept between calls, once tried to save ``get_running_loop()``, did that)."""
    link = KeptLink("gcs")

    async def main() -> tuple[bool, bool]:
        first = await _sent_at_the_next_turn(link, b"main")
        # the main loop runs on (awaiting the thread) while the thread runs its own loop
        second = await asyncio.to_thread(asyncio.run, _sent_at_the_next_turn(link, b"thread"))
        return first, second

    assert asyncio.run(main()) == (True, True)
