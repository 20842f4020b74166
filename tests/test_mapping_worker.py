"""The mapper's worker thread: order kept, back-pressure, failures handed to the caller."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from rugslam.mapping.worker import MapperThread


class _Recorder:
    """A stand-in mapper: commits each sweep one call late; fails on a chosen index."""

    def __init__(self, fail_at: int | None = None) -> None:
        self.seen: list[int] = []
        self.threads: set[str] = set()
        self.fail_at = fail_at

    def add_sweep(self, index: int):
        self.threads.add(threading.current_thread().name)
        if index == self.fail_at:
            raise ValueError(f"bad sweep {index}")
        self.seen.append(index)
        return [(index - 1, np.full(3, index - 1, np.uint32))] if index else []

    def finish(self):
        return [(self.seen[-1], np.full(3, self.seen[-1], np.uint32))]


def test_sweeps_go_through_in_order_in_the_worker():
    mapper = _Recorder()
    worker = MapperThread(mapper, depth=2)
    got = []
    for i in range(20):
        got += worker.submit(lambda i=i: (i,))
    got += worker.finish()
    assert mapper.seen == list(range(20))
    assert [i for i, _ in got] == list(range(20))  # every sweep's labels, once, in order
    assert all(np.all(lab == i) for i, lab in got)
    assert mapper.threads == {"rugslam-mapper"}


def test_a_failure_reaches_the_caller_and_stops_the_work():
    mapper = _Recorder(fail_at=3)
    worker = MapperThread(mapper, depth=1)
    with pytest.raises(ValueError, match="bad sweep 3"):
        for i in range(50):
            worker.submit(lambda i=i: (i,))
        worker.finish()
    assert mapper.seen == [0, 1, 2]  # nothing after the failure was worked
    worker.close()
