"""A batched link's frames leave on the running loop of the caller (``BatchedLink``).

A frame sent from another thread's running loop must leave on that loop at its next turn,
not be queued on the loop the link first sent on, which would not wake for it (a loop
kept between calls, once tried to save ``get_running_loop()``'s ``getpid()``, did that).
"""

from __future__ import annotations

import asyncio

from mavlink_dialect.links import BatchedLink


class KeptLink(BatchedLink):
    """A transport that keeps its batches (the socket's place)."""

    def __init__(self) -> None:
        super().__init__("kept", 1, 1)
        self.batches: list[list[bytes]] = []

    def send_batch(self, frames: list[bytes]) -> None:
        self.batches.append(frames)

    @property
    def connected(self) -> bool:
        return True


async def _sent_at_the_next_turn(link: KeptLink, frame: bytes) -> bool:
    link.send_bytes(frame)
    for _ in range(3):
        await asyncio.sleep(0)
    return [frame] in link.batches


def test_a_frame_sent_from_a_second_thread_leaves_on_that_threads_loop() -> None:
    link = KeptLink()

    async def main() -> tuple[bool, bool]:
        first = await _sent_at_the_next_turn(link, b"main")
        # the main loop runs on (awaiting the thread) while the thread runs its own loop
        second = await asyncio.to_thread(asyncio.run, _sent_at_the_next_turn(link, b"thread"))
        return first, second

    assert asyncio.run(main()) == (True, True)
