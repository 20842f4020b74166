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

The process is forked when the worker is built (the pipeline builds it before its own threads
start, so no lock of theirs is copied held), so it holds the pipeline's own detector
(:class:`rugslam.forked.ForkedWorker`: it ignores Ctrl-C, ends with the main process).
"""

from __future__ import annotations

import time
from multiprocessing.connection import Connection

import numpy as np

from rugslam.errors import RugslamError
from rugslam.forked import ForkedWorker
from rugslam.objects.detection.lidar import LidarDetector, SweepClusters
from rugslam.slam.deskew import SweepMotion
from rugslam.slam.odometry import deskewed
from rugslam.threads import single_threaded_blas


class DetectionProcessError(RugslamError):
    """The detection process failed or is gone."""


class ClusterWorker:
    """``submit(points)`` one sweep, then ``collect()`` its clusters; one sweep at a time.

    ``process=False`` clusters in the calling process at ``collect`` (the same interface).
    """

    def __init__(self, detector: LidarDetector, process: bool = True) -> None:
        self._detector = None if process else detector
        self._pending: tuple | None = None  # inline: the submitted sweep
        self._busy = False
        #: CPU ms the last collected sweep took where it was clustered
        self.cpu_ms = 0.0
        # forked: the process holds this very detector (its config, its weights), nothing pickled
        self._worker = (
            ForkedWorker(self, _serve, (detector,), "rugslam-detect", join_s=5.0) if process else None
        )
        self._conn = self._worker.conn if process else None

    def submit(self, xyz: np.ndarray, times_s: np.ndarray, motion: SweepMotion | None) -> None:
        """Start on a sweep: its valid points (N, 3) m in the lidar frame, their times (N,) s and
        the motion that deskews them (None: they are not deskewed), as
        :meth:`rugslam.slam.odometry.SweepPrediction.deskew_inputs` gives them."""
        if self._busy:  # a step that failed after submitting: its sweep is dropped
            self.collect()
        self._busy = True
        if self._conn is None:
            self._pending = (xyz, times_s, motion)
            return
        try:
            self._conn.send((np.ascontiguousarray(xyz, np.float64), times_s, motion))
        except (BrokenPipeError, OSError) as exc:
            raise DetectionProcessError(f"the detection process is gone ({exc})") from None

    def collect(self) -> tuple[np.ndarray, SweepClusters]:
        """The submitted sweep's deskewed points (N, 3) m and their clusters (waits for them)."""
        if not self._busy:
            raise DetectionProcessError("no sweep was submitted")
        self._busy = False
        if self._conn is None:
            t0 = time.thread_time()
            found = _deskew_and_cluster(self._detector, *self._pending)
            self.cpu_ms, self._pending = 1e3 * (time.thread_time() - t0), None
            return found
        try:
            status, payload, self.cpu_ms = self._conn.recv()
        except (EOFError, OSError):
            raise DetectionProcessError(
                f"the detection process stopped ({self._worker.exit_text()})"
            ) from None
        if status != "ok":
            raise DetectionProcessError(f"detection failed: {payload}")
        return payload

    def close(self) -> None:
        """End the process (idempotent); the inline worker has nothing to end."""
        if self._worker is not None:
            self._worker.close()


def _serve(conn: Connection, detector: LidarDetector) -> None:
    """The process (:class:`rugslam.forked.ForkedWorker`): cluster each sweep received until None
    or the main process's end."""
    with single_threaded_blas():
        while True:
            try:
                sweep = conn.recv()
            except (EOFError, OSError):
                return
            if sweep is None:
                return
            t0 = time.thread_time()
            try:
                reply = ("ok", _deskew_and_cluster(detector, *sweep), 1e3 * (time.thread_time() - t0))
            except Exception as exc:  # handed to the main process, which says what failed
                reply = ("error", f"{type(exc).__name__}: {exc}", 0.0)
            try:
                conn.send(reply)
            except (BrokenPipeError, OSError):  # the main process is gone: nothing to say it to
                return


def _deskew_and_cluster(
    detector: LidarDetector, xyz: np.ndarray, times_s: np.ndarray, motion: SweepMotion | None
) -> tuple[np.ndarray, SweepClusters]:
    points = deskewed(xyz, times_s, motion)
    return points, detector.detect_clusters(points)
