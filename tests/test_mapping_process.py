"""The mapper's process: order kept, large sweeps both ways, reads forwarded, failures and a dead process."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from rugslam.mapping.process import MapperProcess, MapperProcessError


class _Recorder:
    """A stand-in mapper: commits each sweep one call late, its labels as large as its points."""

    def __init__(self, fail_at: int | None = None) -> None:
        self.seen: list[int] = []
        self.ms: list[float] = []
        self.cpu_ms: list[float] = []
        self.fail_at = fail_at
        self.pid = os.getpid()

    def add_sweep(self, index: int, points: np.ndarray):
        if index == self.fail_at:
            raise ValueError(f"bad sweep {index}")
        self.seen.append(index)
        self.ms.append(1.0)
        self.cpu_ms.append(0.5)
        return [(index - 1, np.full(len(points), index - 1, np.uint32))] if index else []

    def finish(self):
        self.ms.append(0.0)
        self.cpu_ms.append(0.0)
        return [(self.seen[-1], np.full(3, self.seen[-1], np.uint32))]

    def raw_points(self):  # what the process saw, and where it ran
        return np.array(self.seen), os.getpid()


@pytest.fixture
def alarm():
    """Fail instead of hanging (a deadlock between the two ends of the pipe)."""
    signal.signal(signal.SIGALRM, lambda *_: pytest.fail("the mapper's process did not answer in 60 s"))
    signal.alarm(60)
    yield
    signal.alarm(0)


def test_large_sweeps_go_through_in_order_and_reads_are_forwarded(alarm):
    mapper = _Recorder()
    worker = MapperProcess(mapper, depth=2)
    points = np.zeros((500_000, 3))  # 12 MB a sweep one way, 2 MB of labels back: more than a pipe holds
    got = []
    for i in range(12):
        got += worker.submit(lambda i=i: (i, points))
    got += worker.finish()
    assert [i for i, _ in got] == list(range(12))  # every sweep's labels, once, in order
    assert all(np.all(lab == i) for i, lab in got)
    seen, pid = worker.raw_points()
    assert seen.tolist() == list(range(12)) and pid != os.getpid()
    assert mapper.seen == []  # the main process's copy never worked
    assert worker.ms == [1.0] * 12 + [0.0] and len(worker.cpu_ms) == 13  # the process's times, mirrored
    worker.close()
    worker.close()  # twice is fine


def test_a_failure_reaches_the_caller(alarm):
    worker = MapperProcess(_Recorder(fail_at=3), depth=1)
    with pytest.raises(ValueError, match="bad sweep 3"):
        for i in range(10):
            worker.submit(lambda i=i: (i, np.zeros((4, 3))))
        worker.finish()
    worker.close()


def test_a_dead_process_is_one_clear_error(alarm):
    worker = MapperProcess(_Recorder(), depth=1)
    worker._worker.process.kill()
    worker._worker.process.join()
    with pytest.raises(MapperProcessError, match="mapper's process"):
        for i in range(3):
            worker.submit(lambda i=i: (i, np.zeros((4, 3))))
        worker.finish()
    worker.close()
