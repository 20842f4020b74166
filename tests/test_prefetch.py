"""The read-ahead thread: same items, same order, same errors, and it stops when closed."""

from __future__ import annotations

import threading
import time

import pytest

from rugslam.io.prefetch import prefetch


def test_yields_every_item_in_order():
    assert list(prefetch(iter(range(50)), depth=3)) == list(range(50))
    assert list(prefetch(range(5), depth=0)) == list(range(5))


def test_an_error_comes_where_the_source_raised_it():
    def source():
        yield 1
        yield 2
        raise ValueError("sweep 3 is corrupt")

    got = []
    with pytest.raises(ValueError, match="sweep 3 is corrupt"):
        for item in prefetch(source(), depth=2):
            got.append(item)
    assert got == [1, 2]


def test_closing_stops_the_thread_and_closes_the_source():
    closed = threading.Event()
    made = []

    def endless():
        try:
            i = 0
            while True:
                made.append(i)
                yield i
                i += 1
        finally:
            closed.set()

    reading = prefetch(endless(), depth=2)
    assert next(reading) == 0
    reading.close()
    assert closed.is_set()  # the source's cleanup ran before close() returned
    assert not any(t.name == "rugslam-prefetch" and t.is_alive() for t in threading.enumerate())
    n = len(made)
    time.sleep(0.3)
    assert len(made) == n <= 4  # nothing is read after close, and at most depth + 1 ahead


def test_items_are_made_ahead_while_the_caller_works():
    made_at = {}

    def slow():
        for i in range(3):
            time.sleep(0.05)
            made_at[i] = time.perf_counter()
            yield i

    reading = prefetch(slow(), depth=2)
    first = next(reading)
    time.sleep(0.2)  # the caller's work on item 0: items 1 and 2 are decoded meanwhile
    asked = time.perf_counter()
    assert [first, *reading] == [0, 1, 2]
    assert made_at[2] < asked
