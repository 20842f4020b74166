"""Longer horizons for tracks that moved (mapping.mover_backward_horizon_s / mover_forward_horizon_s)."""

from __future__ import annotations

import numpy as np

from rugslam.mapping.track_boxes import BoxSettings, TrackBoxes
from rugslam.types import Box3D, TrackedObject


def record(t_s: float, track_id: int, x: float, vx: float) -> TrackedObject:
    box = Box3D(np.array([x, 0.0, 0.85]), np.array([0.5, 0.5, 1.7]), 0.0)
    return TrackedObject(int(round(t_s * 1e9)), track_id, 30, 1.0, box, np.array([vx, 0.0, 0.0]))


def test_a_walker_reaches_further_in_time_than_a_track_that_never_moved():
    s = BoxSettings(backward_horizon_s=0.5, forward_horizon_s=1.0, stationary_travel_m=0.5,
                    mover_backward_horizon_s=2.0, mover_forward_horizon_s=3.0)  # fmt: skip
    boxes = TrackBoxes(s)
    for k in range(11):  # 1 s: the walker covers 1 m, the post stays
        boxes.update([record(10 + 0.1 * k, 1, 0.1 * k, 1.0), record(10 + 0.1 * k, 2, 5.0, 0.0)])
    walker, post = boxes.tracks[1], boxes.tracks[2]
    assert boxes.horizons(walker) == (2.0, 3.0) and boxes.horizons(post) == (0.5, 1.0)
    t = (np.array([8.2, 9.0, 12.0, 13.5]) * 1e9).astype(np.int64)  # 1.8 / 1 s before, 1 / 2.5 s after
    assert boxes.boxes_at(walker, t)[2].tolist() == [True, True, True, True]
    assert boxes.boxes_at(post, t)[2].tolist() == [False, False, True, False]
    np.testing.assert_allclose(boxes.boxes_at(walker, t)[0][:, 0], [-1.8, -1.0, 2.0, 3.5])
    # a track just born has not travelled, but its speed makes it a mover
    boxes.update([record(11.1, 3, 0.0, 1.0)])
    assert boxes.horizons(boxes.tracks[3]) == (2.0, 3.0)
    # the histories stay as long as the longest horizon needs them
    boxes.prune(int(13.9e9))
    assert 1 in boxes.tracks
    assert 1 in [h.track_id for h in boxes.candidates(int(8.1e9), int(8.3e9))]
