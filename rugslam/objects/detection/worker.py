"""A sweep's clusters found in a process of its own, while the main process registers the sweep.

The detector's clustering and classification (:meth:`LidarDetector.detect_clusters`) needs a
sweep's deskewed points and nothing else: no pose, no state. Its pose-dependent part (the
scene's memory, the hand-over to the tracker and the map) is small and runs after the solve.
On a 2-core machine the main process is what bounds the sweeps per second, and a thread cannot
take the clustering off it: small_gicp holds the GIL while it registers. A second process can.
So the pipeline hands each sweep's points to :class:`ClusterWorker` as soon as the odometry has
predicted the sweep's motion (:meth:`rugslam.slam.odometry.Odometry.predict`), registers the
sweep meanwhile, and collects the clusters after the solve: the same clusters, bit for bit, as
:meth:`LidarDetector.detect_clusters` in the main process gives (``detection.process: false``).

The points travel through shared memory mapped before the fork (:class:`SharedSlots`, one slot
per sweep in flight): the pipe carries only the motion, the clusters and which slot holds what.
Through the pipe, a sweep's 4 MB of points and times and the 3 MB of deskewed points that come
back were pickled, sent and unpickled on both sides; a slot costs one copy in and one out. A
sweep too large for a slot goes through the pipe.

Two sweeps may be in flight: ``rugslam map`` submits the next sweep before it collects the
previous one's clusters (:meth:`rugslam.pipeline.Pipeline.stream`), so the process clusters a
sweep during the next one's registration and the main process never waits. The process reads
what it is sent in a thread of its own, so a sweep sent while the process is still handing back
the previous one's clusters does not block either side (each would wait for the other to read).

The process is forked when the worker is built (the pipeline builds it before its own threads
start, so no lock of theirs is copied held), so it holds the pipeline's own detector
(:class:`rugslam.forked.ForkedWorker`: it ignores Ctrl-C, ends with the main process).
"""

from __future__ import annotations

import mmap
import queue
import time
from collections import deque
from multiprocessing.connection import Connection

import numpy as np

from rugslam.errors import RugslamError
from rugslam.forked import ForkedWorker, serve_queued
from rugslam.objects.detection.lidar import LidarDetector, SweepClusters
from rugslam.slam.deskew import SweepMotion
from rugslam.slam.odometry import deskewed
from rugslam.threads import single_threaded_blas

#: Sweeps submitted and not yet collected, at most: the one being registered and the one before.
MAX_IN_FLIGHT = 2
#: Points a sweep may have to travel through shared memory (an Ouster OS1-128 at 2048 columns
#: has 262k); a larger sweep goes through the pipe. The slots take 56 B of address space per
#: point each (memory only where written).
SLOT_POINTS = 400_000


class DetectionProcessError(RugslamError):
    """The detection process failed or is gone."""


class SharedSlots:
    """Anonymous shared memory, mapped before the fork so both processes see it: per slot a
    sweep's input points (capacity, 3) m and times (capacity,) s, and its deskewed points
    (capacity, 3) m, all float64."""

    def __init__(self, slots: int, capacity: int) -> None:
        self.capacity = capacity
        self._map = mmap.mmap(-1, slots * capacity * 7 * 8)  # MAP_SHARED | MAP_ANONYMOUS
        flat = np.frombuffer(self._map, np.float64)
        n = slots * capacity
        self.xyz = flat[: 3 * n].reshape(slots, capacity, 3)
        self.times = flat[3 * n : 4 * n].reshape(slots, capacity)
        self.out = flat[4 * n :].reshape(slots, capacity, 3)


class ClusterWorker:
    """``submit(points, token)`` a sweep, then ``collect(token)`` its clusters, in the order
    submitted; at most :data:`MAX_IN_FLIGHT` sweeps at a time.

    ``process=False`` clusters in the calling process at ``collect`` (the same interface).
    """

    def __init__(self, detector: LidarDetector, process: bool = True) -> None:
        self._detector = None if process else detector
        # (token, inputs) of the sweeps submitted and not collected, oldest first; the inputs are
        # kept only inline (the process holds its own copy)
        self._pending: deque[tuple[int, tuple | None]] = deque()
        #: CPU ms the last collected sweep took where it was clustered
        self.cpu_ms = 0.0
        self._slots = SharedSlots(MAX_IN_FLIGHT, SLOT_POINTS) if process else None
        # forked: the process holds this very detector (its config, its weights), nothing pickled
        self._worker = (
            ForkedWorker(self, _serve, (detector, self._slots), "rugslam-detect", join_s=5.0)
            if process
            else None
        )
        self._conn = self._worker.conn if process else None

    @property
    def in_process(self) -> bool:
        """Whether the sweeps are clustered in a process of their own."""
        return self._conn is not None

    def submit(
        self, xyz: np.ndarray, times_s: np.ndarray, motion: SweepMotion | None, token: int = 0
    ) -> None:
        """Start on a sweep: its valid points (N, 3) m in the lidar frame, their times (N,) s and
        the motion that deskews them (None: they are not deskewed), as
        :meth:`rugslam.slam.odometry.SweepPrediction.deskew_inputs` gives them; ``token`` names
        it for :meth:`collect`."""
        if len(self._pending) >= MAX_IN_FLIGHT:  # a step that failed after submitting: dropped
            self._take(self._pending.popleft()[1])
        if self._conn is None:
            self._pending.append((token, (xyz, times_s, motion)))
            return
        slot = self._free_slot()  # at most MAX_IN_FLIGHT - 1 are in flight here
        n = len(xyz)
        if n <= self._slots.capacity:
            self._slots.xyz[slot, :n] = xyz
            self._slots.times[slot, :n] = times_s
            message = (slot, n, None, None, motion)
        else:
            message = (slot, n, np.ascontiguousarray(xyz, np.float64), times_s, motion)
        try:
            self._conn.send(message)
        except (BrokenPipeError, OSError) as exc:
            raise DetectionProcessError(f"the detection process is gone ({exc})") from None
        self._pending.append((token, (slot, n)))

    def _free_slot(self) -> int:
        """A slot no sweep in flight holds (the process is done with a sweep once it replied)."""
        used = {inputs[0] for _, inputs in self._pending}
        return next(k for k in range(MAX_IN_FLIGHT) if k not in used)

    def collect(self, token: int | None = None) -> tuple[np.ndarray, SweepClusters]:
        """The deskewed points (N, 3) m and clusters of the sweep submitted as ``token`` (the
        oldest where None; waits for them). Sweeps submitted before it and never collected (their
        steps failed) are dropped."""
        while self._pending:
            name, inputs = self._pending.popleft()
            if token is None or name == token:
                return self._take(inputs, keep=True)
            self._take(inputs)
        raise DetectionProcessError("no sweep was submitted")

    def _take(self, inputs: tuple, keep: bool = False) -> tuple[np.ndarray, SweepClusters] | None:
        """One submitted sweep's result (None, and nothing computed inline, where not ``keep``)."""
        if self._conn is None:
            if not keep:
                return None
            t0 = time.thread_time()
            found = _deskew_and_cluster(self._detector, *inputs)
            self.cpu_ms = 1e3 * (time.thread_time() - t0)
            return found
        try:
            status, payload, cpu_ms = self._conn.recv()
        except (EOFError, OSError):
            raise DetectionProcessError(
                f"the detection process stopped ({self._worker.exit_text()})"
            ) from None
        if not keep:
            return None
        if status != "ok":
            raise DetectionProcessError(f"detection failed: {payload}")
        self.cpu_ms = cpu_ms
        points, clusters = payload
        if points is None:  # in the slot: copied out, the slot is reused two sweeps later
            slot, n = inputs
            points = self._slots.out[slot, :n].copy()
        return points, clusters

    def close(self) -> None:
        """End the process (idempotent); the inline worker has nothing to end."""
        self._pending.clear()
        if self._worker is not None:
            self._worker.close()


def _serve(conn: Connection, detector: LidarDetector, slots: SharedSlots) -> None:
    """The process (:class:`rugslam.forked.ForkedWorker`): cluster each sweep received until None
    or the main process's end. The pipe is read and written by threads of their own
    (:func:`rugslam.forked.serve_queued`), so the main process sends the next sweep while this
    one's reply is still unread, and the next sweep is clustered meanwhile."""
    serve_queued(conn, lambda sweeps, replies: _cluster_each(sweeps, replies, detector, slots))


def _cluster_each(
    sweeps: queue.SimpleQueue, replies: queue.SimpleQueue, detector: LidarDetector, slots: SharedSlots
) -> None:
    with single_threaded_blas():
        while (sweep := sweeps.get()) is not None:
            t0 = time.thread_time()
            try:
                reply = ("ok", _cluster_slot(detector, slots, *sweep), 1e3 * (time.thread_time() - t0))
            except Exception as exc:  # handed to the main process, which says what failed
                reply = ("error", f"{type(exc).__name__}: {exc}", 0.0)
            replies.put(reply)


def _cluster_slot(
    detector: LidarDetector,
    slots: SharedSlots,
    slot: int,
    n: int,
    xyz: np.ndarray | None,
    times_s: np.ndarray | None,
    motion: SweepMotion | None,
) -> tuple[np.ndarray | None, SweepClusters]:
    """One sweep in the process: its inputs from ``slot`` (or the message, ``xyz`` not None), its
    deskewed points back into the slot (None in the reply) or, for a sweep sent whole, in it."""
    if xyz is not None:
        return _deskew_and_cluster(detector, xyz, times_s, motion)
    points, clusters = _deskew_and_cluster(detector, slots.xyz[slot, :n], slots.times[slot, :n], motion)
    slots.out[slot, :n] = points
    return None, clusters


def _deskew_and_cluster(
    detector: LidarDetector, xyz: np.ndarray, times_s: np.ndarray, motion: SweepMotion | None
) -> tuple[np.ndarray, SweepClusters]:
    points = deskewed(xyz, times_s, motion)
    return points, detector.detect_clusters(points)
