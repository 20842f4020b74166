"""Bridges over a tracker's losses: an actor lost and found again as a new track is one object.

The tracker loses an actor it cannot see for a while (occlusion behind a trunk, a stretch of
missed detections) and, when it finds it again, starts a new track: to the mapper these are two
objects, and the sweeps between them lie beyond the first track's forward horizon and before the
second's backward one, so the actor's points there stay in the map (on the training scenarios
this was the largest single cause of preserved dynamic voxels, see tools/map_replay.py causes).

When a track is born, the mapper looks for an ended track that it continues: one whose last
report lies at most ``max_gap_s`` before the new track's first, and whose constant-velocity
prediction to that instant lies within ``gate_m + gate_mps * gap`` (m, x-y) of the new track's
first centre (the nearest such one; each ended track continues at most one). The pair becomes a
*bridge*: a history of two reports, the old track's last and the new track's first, whose box is
interpolated between them (:class:`~rugslam.mapping.track_boxes.TrackBoxes`; a bridge has no
box outside its span, the two real tracks extrapolate themselves). The sweeps of the gap that are
still in the mapper's delay buffer are cleaned by it: the bridge reaches back at most
``mapping.delay_sweeps`` sweeps.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from rugslam.mapping.track_boxes import TrackHistory
from rugslam.types import NS_PER_S


class TrackLinker:
    """Finds, for newly born tracks, the ended track each continues; makes the bridges."""

    def __init__(self, max_gap_s: float, gate_m: float, gate_mps: float) -> None:
        self.max_gap_ns = int(max_gap_s * NS_PER_S)
        self.gate_m = float(gate_m)
        self.gate_mps = float(gate_mps)
        self._linked: set[int] = set()  # ended tracks already continued
        self._next_id = -1  # bridges take negative ids: never a tracker's

    def bridges(self, tracks: dict[int, TrackHistory], born: Iterable[TrackHistory]) -> list[TrackHistory]:
        """Bridges from ended tracks (in ``tracks``, the mapper's histories) to the ``born`` ones."""
        out = []
        for new in born:
            t_b = new.stamps[0]
            c_b = new.boxes[0][:2]
            best, best_d = None, np.inf
            for h in tracks.values():
                if h is new or h.track_id < 0 or h.track_id in self._linked:
                    continue
                t_d = h.stamps[-1]
                gap = t_b - t_d
                if gap <= 0 or gap > self.max_gap_ns:
                    continue  # still reported (a second object), or lost too long ago
                gap_s = gap / NS_PER_S
                predicted = h.boxes[-1][:2] + h.velocities[-1][:2] * gap_s
                d = float(np.hypot(*(predicted - c_b)))
                if d <= self.gate_m + self.gate_mps * gap_s and d < best_d:
                    best, best_d = h, d
            if best is None:
                continue
            self._linked.add(best.track_id)
            bridge = TrackHistory(self._next_id, new.class_id, span_only=True)
            self._next_id -= 1
            bridge.stamps = [best.stamps[-1], t_b]
            bridge.boxes = [best.boxes[-1].copy(), new.boxes[0].copy()]
            bridge.velocities = [best.velocities[-1].copy(), new.velocities[0].copy()]
            bridge.stds = [best.stds[-1], new.stds[0]]
            out.append(bridge)
        return out

    def forget(self, alive: Iterable[int]) -> None:
        """Keep the linked marks of the tracks still held only (the mapper prunes its histories)."""
        self._linked &= set(alive)
