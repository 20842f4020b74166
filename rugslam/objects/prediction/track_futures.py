"""Futures of a run's confirmed tracks at every sweep: what `rugslam map` writes to futures.csv.

Each track's history is its box centres in ``map`` at the sweeps that reported it. Histories
are resampled in time to the predictor's rate (``prediction.hz``, 10 Hz by default: whatever
the lidar's rate, the futures come every 0.1 s) and predicted ``prediction.future_steps``
steps ahead (4 s) by the configured predictor: MANTRA + Kalman filter with a model
(``prediction.model_dir``, e.g. ``shipped``, the package's), the Kalman filter alone with none
(``model_dir: null``, the default) and for tracks younger than MANTRA's 2 s of history.

With ``prediction.online_memory`` the memory keeps learning, as MANTRA's does at test time: when
a track ends (the tracker no longer reports it), its history (up to ``HISTORY_S``) is cut into
(past, future) windows and offered to the memory controller, which writes those the memory
gets wrong (``Predictor.write_memory``); later tracks read them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rugslam.config import PredictionConfig
from rugslam.types import NS_PER_S, Futures, TrackReport

#: s of history kept per track (MANTRA reads 2 s at 10 Hz); a track unseen this long is dropped
HISTORY_S = 10.0


@dataclass
class _History:
    stamps_ns: list[int] = field(default_factory=list)
    centres: list[np.ndarray] = field(default_factory=list)


#: a track's smoothed recent states: stamps (S,) int64 ns and positions (S, 3) m in ``map``
Smoothed = Callable[[int], tuple[np.ndarray, np.ndarray]]


def _refine(h: _History, stamps_ns: np.ndarray, positions: np.ndarray) -> None:
    """Overwrite the history's points at the smoothed stamps with the smoothed positions."""
    at = {int(t): k for k, t in enumerate(stamps_ns.tolist())}
    for j in range(len(h.stamps_ns) - 1, -1, -1):
        k = at.get(h.stamps_ns[j])
        if k is None:
            break  # older than the smoother's window
        h.centres[j] = positions[k]


def ended_tracks(before: list[int], now: list[int]) -> list[int]:
    """Ids reported the sweep before and not now: the tracker ended them (ids are not reused)."""
    current = set(now)
    return [t for t in before if t not in current]


class TrackFutures:
    """Keeps the tracks' histories and predicts their futures, sweep by sweep."""

    def __init__(self, cfg: PredictionConfig):
        from rugslam.objects.prediction.predictor import Predictor  # torch: only when objects run

        self.cfg = cfg
        self.predictor = Predictor.from_config(cfg)
        self.step_ns = int(round(NS_PER_S / self.predictor.hz))
        self._tracks: dict[int, _History] = {}
        self._reported: list[int] = []  # the last sweep's track ids
        self.written = 0  # memories written online
        #: where a list, every sweep's predictor input is appended to it: (stamp ns, track ids,
        #: their histories as predicted); training from a run's own tracks reads it
        self.inputs: list[tuple[int, list[int], list[np.ndarray]]] | None = None

    def update(self, report: TrackReport, smoothed: Smoothed | None = None) -> Futures | None:
        """Add the sweep's tracks to their histories; the futures of those reported (None: none).

        ``smoothed(track_id)`` -> (stamps ns, positions (S, 3) m), where given (the object
        landmarks' fixed-lag smoother), replaces the recent history by its refined states."""
        for i, track_id in enumerate(report.ids.tolist()):
            h = self._tracks.setdefault(int(track_id), _History())
            h.stamps_ns.append(report.stamp_ns)
            h.centres.append(np.asarray(report.boxes[i, :3], float))
            if smoothed is not None:
                _refine(h, *smoothed(int(track_id))[:2])
        oldest = report.stamp_ns - int(HISTORY_S * NS_PER_S)
        ids = [int(t) for t in report.ids]
        if self.cfg.online_memory:
            for track_id in ended_tracks(self._reported, ids):
                h = self._tracks.get(track_id)
                if h is not None:  # its history as last predicted (the smoother no longer refines it)
                    last = self._resampled(h, h.stamps_ns[-1] - int(HISTORY_S * NS_PER_S))
                    self.written += self.predictor.write_memory(last)
        self._reported = ids
        for track_id in [t for t, h in self._tracks.items() if h.stamps_ns[-1] < oldest]:
            del self._tracks[track_id]
        if len(report.ids) == 0:
            return None
        histories = [self._resampled(self._tracks[t], oldest) for t in ids]
        if self.inputs is not None:
            self.inputs.append((report.stamp_ns, ids, histories))
        return self.predictor.predict(histories, ids, k=1)

    def _resampled(self, h: _History, oldest_ns: int) -> np.ndarray:
        """(L, 3) the history at the predictor's rate, ending at its newest point."""
        keep = [k for k, s in enumerate(h.stamps_ns) if s >= oldest_ns]
        h.stamps_ns = [h.stamps_ns[k] for k in keep]
        h.centres = [h.centres[k] for k in keep]
        stamps = np.array(h.stamps_ns, np.int64)
        centres = np.array(h.centres)
        if len(stamps) == 1:
            return centres
        times = stamps[-1] - np.arange(0, stamps[-1] - stamps[0] + 1, self.step_ns)[::-1]
        return np.column_stack([np.interp(times, stamps, centres[:, a]) for a in range(3)])
