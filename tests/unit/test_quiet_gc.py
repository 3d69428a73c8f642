"""The real-time loops' garbage collection between two periods (mavlink_dialect.event_loop)."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from typing import Any

import pytest

from mavlink_dialect.event_loop import BACKSTOP_FACTOR, QuietCollector


@pytest.fixture
def thresholds() -> Iterator[tuple[int, int, int]]:
    """The process's thresholds, put back whatever a test does."""
    saved = gc.get_threshold()
    gc.set_threshold(700, 10, 10)
    try:
        yield gc.get_threshold()
    finally:
        gc.set_threshold(*saved)


def automatic_collections() -> list[int]:
    """Generations of the collections the collector runs from now on (a gc callback)."""
    seen: list[int] = []

    def note(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            seen.append(info["generation"])

    gc.callbacks.append(note)
    return seen


def test_on_the_automatic_collector_waits_and_off_it_is_back(thresholds: tuple) -> None:
    q = QuietCollector()
    q.start()
    q.start()  # a second user
    assert gc.get_threshold() == (700 * BACKSTOP_FACTOR, 10, 10)
    q.stop()
    assert q.on and gc.get_threshold()[0] == 700 * BACKSTOP_FACTOR
    q.stop()
    assert not q.on and gc.get_threshold() == thresholds
    q.stop()  # one stop too many changes nothing
    assert gc.get_threshold() == thresholds


def test_the_collection_due_runs_when_called_not_while_allocating(thresholds: tuple) -> None:
    q = QuietCollector()
    gc.collect()
    seen = automatic_collections()
    try:
        q.start()
        kept = [[i] for i in range(2000)]  # past the usual threshold, below the backstop
        assert seen == []
        assert gc.get_count()[0] > 700
        assert q.collect() == 0
        assert seen == [0]
        assert gc.get_count()[0] < 50
        assert q.collect() is None  # nothing due
        assert q.collections == [1, 0, 0]
    finally:
        q.stop()
        gc.callbacks.pop()
    assert len(kept) == 2000


def test_the_generation_is_the_one_the_automatic_collector_would_take(
        thresholds: tuple) -> None:
    q = QuietCollector()
    gc.collect()
    q.start()
    try:
        gens = []
        for _ in range(25):
            junk = [[i] for i in range(800)]
            gens.append(q.collect())
            del junk
    finally:
        q.stop()
    # as CPython: gen 1 once its count (gen-0 collections since) is past its threshold, 10
    assert gens[:12] == [0] * 11 + [1]
    assert gens.count(1) == 2 and None not in gens


def test_off_or_with_the_collector_disabled_nothing_is_collected(thresholds: tuple) -> None:
    q = QuietCollector()
    junk = [[i] for i in range(1000)]
    assert q.collect() is None  # off
    q.start()
    gc.disable()
    try:
        assert q.collect() is None
    finally:
        gc.enable()
        q.stop()
    assert len(junk) == 1000


def test_a_threshold_of_zero_stays_no_automatic_collection(thresholds: tuple) -> None:
    gc.set_threshold(0, 10, 10)
    q = QuietCollector()
    q.start()
    try:
        assert gc.get_threshold()[0] == 0
        junk = [[i] for i in range(1000)]
        assert q.collect() is None
    finally:
        q.stop()
    assert gc.get_threshold() == (0, 10, 10) and len(junk) == 1000
