"""The static mapper in a thread of its own, so that the clean map overlaps the next sweep.

Why a thread: the mapper (:class:`~rugslam.mapping.removal.StaticMapper`) decides each sweep
``mapping.delay_sweeps`` sweeps late anyway, and nothing upstream reads its state during a run,
so it can take its sweeps from a queue while the main thread registers, detects and tracks the
next ones. Its work is mostly large numpy operations (sorts, gathers, arithmetic) that release
the GIL, so on two cores it runs beside the odometry instead of after it. The queue is short
(``depth`` sweeps): a mapper slower than the rest holds the caller back instead of piling up
sweeps in memory.

The mapper's outputs are exactly those of the inline mapper: the same sweeps, in the same order,
through the same object; only *when* the caller sees each sweep's labels changes (a sweep or
two later). :meth:`MapperThread.drain` waits for every submitted sweep, after which the mapper
may be read (maps, counts) by the caller.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable

import numpy as np

from rugslam.mapping.removal import StaticMapper

#: A sweep's call, prepared in the worker: () -> StaticMapper.add_sweep's arguments.
Job = Callable[[], tuple]
Labels = list[tuple[int, np.ndarray]]


class MapperThread:
    """Runs ``mapper.add_sweep`` for submitted sweeps in one worker thread, in order."""

    def __init__(self, mapper: StaticMapper, depth: int = 2) -> None:
        self.mapper = mapper
        self._todo: queue.Queue[Job | None] = queue.Queue(maxsize=max(depth, 1))
        self._done: queue.SimpleQueue[Labels] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._work, name="rugslam-mapper", daemon=True)
        self._thread.start()

    def submit(self, job: Job) -> Labels:
        """Queue one sweep (``job`` builds its add_sweep arguments, in the worker); returns the
        labels of the sweeps committed since the last call. Blocks while ``depth`` sweeps wait."""
        self._raise()
        self._todo.put(job)
        return self.collect()

    def collect(self) -> Labels:
        """The labels of the sweeps committed since the last call, in commit order."""
        out: Labels = []
        while True:
            try:
                out += self._done.get_nowait()
            except queue.Empty:
                return out

    def wait(self) -> None:
        """Wait until every submitted sweep went through the mapper (their labels stay to be
        collected); the mapper may be read meanwhile, until the next :meth:`submit`."""
        self._todo.join()
        self._raise()

    def drain(self) -> Labels:
        """Wait until every submitted sweep went through the mapper; their labels."""
        self.wait()
        return self.collect()

    def finish(self) -> Labels:
        """Every submitted sweep, then the mapper's held ones (:meth:`StaticMapper.finish`);
        the worker stops. The mapper is the caller's again."""
        out = self.drain()
        self.close()
        return out + self.mapper.finish()

    def close(self) -> None:
        """Stop the worker after the sweeps already queued (idempotent)."""
        if not self._closed:
            self._closed = True
            self._todo.put(None)
            self._thread.join()

    def _work(self) -> None:
        while True:
            job = self._todo.get()
            try:
                if job is None:
                    return
                if self._error is None:  # after a failure the queue is emptied, not worked
                    self._done.put(self.mapper.add_sweep(*job()))
            except BaseException as exc:  # handed to the caller at its next call
                self._error = exc
            finally:
                self._todo.task_done()

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error
