"""The static mapper in a process of its own: both cores of a 2-core machine at work.

:class:`~rugslam.mapping.worker.MapperThread` overlaps the mapper with the next sweeps, but a
thread shares the main process's GIL, and the main process (registration, whose small_gicp
holds the GIL, tracking, the mapper's own Python) is what bounds the sweeps per second.
:class:`MapperProcess` runs the same :class:`~rugslam.mapping.removal.StaticMapper` in a forked
process, with MapperThread's interface (``submit``, ``collect``, ``wait``, ``drain``,
``finish``) and the reads the pipeline makes of the mapper afterwards (the maps, the times),
forwarded. Every sweep goes through the same object in the same order, so the outputs are the
inline mapper's, bit for bit; the labels arrive a sweep or two later. It is opt-in
(``mapping.process``): on this project's 2-core machine the thread is 3-5 % faster, idle or
beside another job (the README's "The detection process" paragraph), because the numpy work the mapper
is made of releases the GIL anyway and a sweep's arguments cost a few ms to send.

A sweep's arguments are made in the main process and sent whole (some 5 MB: points, times,
validity, intensity, tracks), which costs the main process a few ms against the mapper's
30-50. At most ``depth`` sweeps are in flight: a slower mapper holds the caller back instead of
piling sweeps up. The process (:class:`rugslam.forked.ForkedWorker`) ignores Ctrl-C and ends with
the main process.
"""

from __future__ import annotations

import pickle
import queue
from multiprocessing.connection import Connection
from typing import Any

from rugslam.errors import RugslamError
from rugslam.forked import ForkedWorker, serve_queued
from rugslam.mapping.removal import StaticMapper
from rugslam.mapping.worker import Job, Labels
from rugslam.threads import single_threaded_blas

#: The mapper's methods the main process may call once the queue is drained.
READS = ("raw_points", "static_points", "raw_intensities", "static_intensities", "timing_ms")


class MapperProcessError(RugslamError):
    """The mapper's process is gone."""


class MapperProcess:
    """``mapper.add_sweep`` for each submitted sweep, in a forked process, in order.

    ``ms`` and ``cpu_ms`` mirror the mapper's own lists (filled as the process reports each
    call); :meth:`raw_points` and the other :data:`READS` ask the process.
    """

    def __init__(self, mapper: StaticMapper, depth: int = 2) -> None:
        self.depth = max(depth, 1)
        self.ms: list[float] = []
        self.cpu_ms: list[float] = []
        self._in_flight = 0  # calls sent whose reply has not been read
        self._labels: Labels = []
        # forked: the process holds this very mapper (empty so far), nothing pickled
        self._worker = ForkedWorker(self, _serve, (mapper,), "rugslam-mapper")
        self._conn = self._worker.conn

    # -- MapperThread's interface -------------------------------------------------------

    def submit(self, job: Job) -> Labels:
        """Send one sweep (``job()`` makes its add_sweep arguments, here); the labels of the
        sweeps committed since the last call. Blocks while ``depth`` sweeps are in flight."""
        self._send(("add_sweep", job()))
        while self._in_flight > self.depth:
            self._receive()
        return self.collect()

    def collect(self) -> Labels:
        """The labels of the sweeps committed since the last call, in commit order."""
        while self._in_flight and self._conn.poll():
            self._receive()
        out, self._labels = self._labels, []
        return out

    def wait(self) -> None:
        """Wait until every sent sweep went through the mapper (their labels stay to be collected)."""
        while self._in_flight:
            self._receive()

    def drain(self) -> Labels:
        self.wait()
        return self.collect()

    def finish(self) -> Labels:
        """Every sent sweep, then the mapper's held ones (:meth:`StaticMapper.finish`). The
        process stays, for the maps; :meth:`close` ends it."""
        self._send(("finish", ()))
        return self.drain()

    def close(self) -> None:
        """End the process (idempotent)."""
        self._worker.close()

    # -- the mapper's reads -------------------------------------------------------------

    def __getattr__(self, name: str) -> Any:
        if name not in READS:
            raise AttributeError(name)
        return lambda: self._call(name)

    # -- the pipe -----------------------------------------------------------------------

    def _call(self, name: str) -> Any:
        self.wait()  # replies come in order: the sweeps first
        self._send(("read", name))
        return self._receive()

    def _send(self, message: tuple) -> None:
        try:
            self._conn.send(message)
        except (BrokenPipeError, OSError) as exc:
            raise MapperProcessError(f"the mapper's process is gone ({exc})") from None
        self._in_flight += 1

    def _receive(self) -> Any:
        try:
            kind, payload = self._conn.recv()
        except (EOFError, OSError):
            raise MapperProcessError(f"the mapper's process stopped ({self._worker.exit_text()})") from None
        self._in_flight -= 1
        if kind == "error":
            raise payload
        if kind == "labels":
            labels, ms, cpu_ms = payload
            self._labels += labels
            self.ms.append(ms)
            self.cpu_ms.append(cpu_ms)
            return None
        return payload


def _serve(conn: Connection, mapper: StaticMapper) -> None:
    """The process (:class:`rugslam.forked.ForkedWorker`): the mapper's calls in the order
    received, until None or the main process's end (the pipe read and written by threads of
    their own while the mapper works: :func:`rugslam.forked.serve_queued`)."""
    serve_queued(conn, lambda requests, replies: _work(requests, mapper, replies))


def _work(requests: queue.SimpleQueue, mapper: StaticMapper, replies: queue.SimpleQueue) -> None:
    with single_threaded_blas():
        while True:
            message = requests.get()
            if message is None:
                return
            name, args = message
            try:
                if name == "read":
                    reply: tuple = ("value", getattr(mapper, args)())
                else:  # add_sweep or finish: labels, and the call's own times
                    labels = getattr(mapper, name)(*args)
                    reply = ("labels", (labels, mapper.ms[-1], mapper.cpu_ms[-1]))
            except Exception as exc:  # handed to the main process at its next read
                reply = ("error", _picklable(exc))
            replies.put(reply)


def _picklable(exc: Exception) -> Exception:
    """``exc`` if it survives pickling (its type and message reach the main process), else its text."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return MapperProcessError(f"the mapper failed: {type(exc).__name__}: {exc}")
