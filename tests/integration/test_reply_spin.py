"""The reply spin of a TCP link (issue 15): the answer read by the spin, in order, bounded.

A real :class:`~mavlink_dialect.links.TcpLink` on 127.0.0.1 talks to a peer on a plain
blocking socket in a thread (a second event loop would not run while the first spins).
The peer answers each frame with MAVLink frames of its own, sometimes in two writes; the
link must hand every message to its owner once, in order, whether the spin or the event
loop read the bytes; a peer that does not answer costs a bounded spin, then none.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from typing import Any

import pytest

from mavlink_dialect import mavlink, reply_spin, spin_gate
from mavlink_dialect.links import TcpLink, encode_frame, make_codec
from mavlink_dialect.reply_spin import ReplySpin, spin_from_env

PEER = make_codec(1, 25)


@pytest.fixture(autouse=True)
def tight_exchange(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every write counts as part of a lockstep exchange (the thread peer is slow to answer)."""
    monkeypatch.setattr(reply_spin, "TIGHT_S", 60.0)
    monkeypatch.setattr(ReplySpin, "open_spins", 0)  # whatever links other tests left open


def _answer(k: int) -> bytes:
    """Three frames the peer sends for request ``k`` (as the simulator's sample)."""
    return b"".join(encode_frame(PEER, m) for m in (
        mavlink.MAVLink_hil_state_quaternion_message(k, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0,
                                                     0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_attitude_quaternion_message(k, 1, 0, 0, 0, 0, 0, 0, [0, 0, 0, 0]),
        mavlink.MAVLink_named_value_float_message(k, b"K", float(k))))


class Peer(threading.Thread):
    """Accepts one connection; answers every frame it reads, or keeps silent (``answer``)."""

    def __init__(self, answer: bool, split: bool = False) -> None:
        super().__init__(daemon=True)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.answer, self.split = answer, split
        self.requests = 0

    def run(self) -> None:
        conn, _ = self.server.accept()
        with conn:
            parser = make_codec(25, 25)
            while True:
                data = conn.recv(4096)
                if not data:
                    return
                for _ in parser.parse_buffer(data) or ():
                    self.requests += 1
                    if not self.answer:
                        continue
                    out = _answer(self.requests)
                    if self.split:  # the second part after a pause: the loop may read it
                        conn.sendall(out[:40])
                        time.sleep(0.002)
                        conn.sendall(out[40:])
                    else:
                        conn.sendall(out)


def _request(k: int) -> Any:
    return mavlink.MAVLink_hil_actuator_controls_message(k, [0.5] * 16, 129, 1)


async def _exchange(peer: Peer, spin_s: float, requests: int) -> tuple[TcpLink, list[Any]]:
    got: list[Any] = []
    answered = asyncio.Event()
    loop = asyncio.get_running_loop()

    def on_message(msg: Any, link: Any, addr: Any) -> None:
        got.append(msg)
        if msg.get_type() == "NAMED_VALUE_FLOAT":
            answered.set()

    _, link = await loop.create_connection(
        lambda: TcpLink("peer", 1, 1, on_message, reply_spin_s=spin_s), "127.0.0.1", peer.port)
    for k in range(requests):
        answered.clear()
        link.send(_request(k))
        if peer.answer:
            await asyncio.wait_for(answered.wait(), 10)
        else:
            for _ in range(4):  # the spin's turns of the loop
                await asyncio.sleep(0)
    link.close()
    await link.wait_closed()
    return link, got


def test_answers_read_by_the_spin_reach_the_owner_in_order() -> None:
    peer = Peer(answer=True)
    peer.start()
    link, got = asyncio.run(_exchange(peer, spin_s=2.0, requests=20))
    assert [m.get_type() for m in got] == ["HIL_STATE_QUATERNION", "ATTITUDE_QUATERNION",
                                           "NAMED_VALUE_FLOAT"] * 20
    assert [m.time_boot_ms for m in got[1::3]] == list(range(1, 21))
    assert link.spin is not None
    stats = link.spin.stats
    assert stats["misses"] == 0  # a 2 s spin outlasts any answer (it may yield the CPU)


def test_the_spin_reads_what_is_there_once_the_queued_callbacks_ran() -> None:
    """:class:`ReplySpin` alone on a socket pair: the answer is waiting when it spins."""
    a, b = socket.socketpair()
    a.setblocking(False)
    order: list[str] = []

    async def main() -> ReplySpin:
        loop = asyncio.get_running_loop()
        spin = ReplySpin(loop, a.fileno(), lambda data: order.append(data.decode()),
                         lambda: True, spin_s=5.0)
        b.sendall(b"answer")
        spin.arm()  # the write
        spin.arm()  # a second write before the spin ran: one spin, behind both
        loop.call_soon(order.append, "queued after the write")
        for _ in range(6):
            await asyncio.sleep(0)
        return spin

    with a, b:
        spin = asyncio.run(main())
    assert order == ["queued after the write", "answer"]
    assert spin.stats["hits"] == 1 and spin.stats["misses"] == 0


def test_an_answer_split_across_reads_is_parsed_whole() -> None:
    peer = Peer(answer=True, split=True)
    peer.start()
    link, got = asyncio.run(_exchange(peer, spin_s=2.0, requests=5))
    assert [m.get_type() for m in got] == ["HIL_STATE_QUATERNION", "ATTITUDE_QUATERNION",
                                           "NAMED_VALUE_FLOAT"] * 5
    assert link.dropped["bad_data"] == 0


def test_a_silent_peer_costs_a_bounded_spin_then_none() -> None:
    peer = Peer(answer=False)
    peer.start()
    # the first write has no previous one (no spin), then 3 misses, 64 skipped, 1 miss (a
    # spin that lost the core to another process counts as a miss)
    writes = 1 + spin_gate.MISSES + spin_gate.SKIPS + 1
    t0 = time.perf_counter()
    link, got = asyncio.run(_exchange(peer, spin_s=0.002, requests=writes))
    assert got == []
    assert link.spin is not None
    stats = link.spin.stats
    assert stats["misses"] + stats["yielded"] == spin_gate.MISSES + 1, stats
    assert stats["skipped"] == spin_gate.SKIPS, stats
    assert stats["hits"] == 0
    # each spin ends at its deadline (a turn of the spin is one non-blocking read)
    assert stats["spin_s"] < 4 * 0.002 + 1.0
    assert time.perf_counter() - t0 < 30


def test_writes_paced_by_a_clock_are_not_followed_by_a_spin(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(reply_spin, "TIGHT_S", 0.0)  # every write "a period" after the last
    peer = Peer(answer=False)
    peer.start()
    link, _ = asyncio.run(_exchange(peer, spin_s=0.5, requests=10))
    assert link.spin is not None
    assert link.spin.stats == {"hits": 0, "misses": 0, "yielded": 0, "skipped": 0,
                               "spin_s": 0.0}


def test_a_process_with_several_links_does_not_spin() -> None:
    """A fleet's simulator serves N autopilots: it must not wait on one of them."""
    a, b = socket.socketpair()
    c, d = socket.socketpair()
    a.setblocking(False)
    c.setblocking(False)

    async def main() -> list[ReplySpin]:
        loop = asyncio.get_running_loop()
        spins = [ReplySpin(loop, s.fileno(), lambda data: None, lambda: True, spin_s=5.0)
                 for s in (a, c)]
        for _ in range(3):
            for spin in spins:
                spin.arm()
            for _ in range(4):
                await asyncio.sleep(0)
        spins[1].close()
        assert ReplySpin.open_spins == 1
        b.sendall(b"x")
        spins[0].arm()  # the only link left: it spins again
        for _ in range(4):
            await asyncio.sleep(0)
        return spins

    with a, b, c, d:
        spins = asyncio.run(main())
    assert spins[1].stats == {"hits": 0, "misses": 0, "yielded": 0, "skipped": 0,
                              "spin_s": 0.0}
    assert spins[0].stats["hits"] == 1 and spins[0].stats["misses"] == 0


def test_no_spin_when_off() -> None:
    peer = Peer(answer=True)
    peer.start()
    link, got = asyncio.run(_exchange(peer, spin_s=0.0, requests=3))
    assert link.spin is None
    assert len(got) == 9


def test_a_blocking_descriptor_is_never_spun_on() -> None:
    a, b = socket.socketpair()
    with a, b:
        assert not ReplySpin.usable(a.fileno())
        a.setblocking(False)
        assert ReplySpin.usable(a.fileno())
    assert not ReplySpin.usable(-1)


@pytest.mark.parametrize(("text", "spin_s"), [(None, reply_spin.DEFAULT_SPIN_S),
                                             ("", reply_spin.DEFAULT_SPIN_S), ("0", 0.0),
                                             ("250", 250e-6)])
def test_spin_length_from_the_environment(text: str | None, spin_s: float) -> None:
    assert spin_from_env(text) == pytest.approx(spin_s)


@pytest.mark.parametrize("text", ["abc", "-5", "1e9", "nan"])
def test_a_bad_spin_length_is_said_and_ignored(text: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert spin_from_env(text) == reply_spin.DEFAULT_SPIN_S
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "BA_TCP_SPIN_US" in err and "ignored" in err
