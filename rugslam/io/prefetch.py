"""Read ahead: an iterator's next items made in a background thread while the caller works.

Decoding a sweep (decompressing the bag's chunk, parsing the PointCloud2, assembling the
IMU window) is about a tenth of a sweep's work and needs nothing from the pipeline, so
`rugslam map` lets a second thread do it for the next sweeps while the main thread registers,
detects and cleans the current one: numpy, zstd and the C++ stages release the GIL, so the
two cores of a laptop are both used.

``prefetch(items, depth)`` yields exactly what ``items`` yields, in order; an exception
raised by ``items`` is raised by ``prefetch`` at the same place in the sequence. Closing the
returned generator (a ``break`` in the caller's loop, Ctrl-C) stops the thread before it
returns, so whatever ``items`` reads from (an open bag) can be closed right after.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

_END = object()  # the producer's last word: the items are exhausted
_POLL_S = 0.1  # s, how often a blocked producer checks whether the consumer has gone


class _Raised:
    """An exception of the producer, carried to the consumer."""

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


def prefetch(items: Iterable[T], depth: int = 2) -> Iterator[T]:
    """``items`` made up to ``depth`` ahead in a daemon thread (``depth`` <= 0: no thread)."""
    if depth <= 0:
        yield from items
        return
    ready: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    source = iter(items)

    def produce() -> None:
        try:
            for item in source:
                if not _put(ready, item, stop):
                    return
            _put(ready, _END, stop)
        except BaseException as exc:  # noqa: BLE001 - every kind goes to the consumer, as raised
            _put(ready, _Raised(exc), stop)
        finally:
            close = getattr(source, "close", None)
            if close is not None:  # a generator's own cleanup runs here, in its thread
                close()

    worker = threading.Thread(target=produce, name="rugslam-prefetch", daemon=True)
    worker.start()
    try:
        while True:
            item = ready.get()
            if item is _END:
                return
            if isinstance(item, _Raised):
                raise item.exc
            yield item
    finally:
        stop.set()
        worker.join()


def _put(ready: queue.Queue, item: object, stop: threading.Event) -> bool:
    """Hand ``item`` over, waiting for room; False once the consumer has stopped."""
    while not stop.is_set():
        try:
            ready.put(item, timeout=_POLL_S)
            return True
        except queue.Full:
            continue
    return False
