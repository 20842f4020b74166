"""Bridges over a tracker's losses (rugslam.mapping.track_links) and the mapper's use of them."""

from __future__ import annotations

import numpy as np

from rugslam.config import MappingConfig
from rugslam.io.labels import MOVING, STATIC
from rugslam.mapping.removal import StaticMapper
from rugslam.mapping.track_boxes import BoxSettings, TrackBoxes
from rugslam.mapping.track_links import TrackLinker
from rugslam.types import Box3D, TrackedObject


def record(t_s: float, track_id: int, x: float, y: float = 0.0, vx: float = 1.0) -> TrackedObject:
    box = Box3D(np.array([x, y, 0.85]), np.array([0.5, 0.5, 1.7]), 0.0)
    return TrackedObject(int(round(t_s * 1e9)), track_id, 30, 1.0, box, np.array([vx, 0.0, 0.0]))


def test_a_new_track_on_the_lost_ones_path_is_bridged_and_boxed_over_the_gap():
    boxes = TrackBoxes(BoxSettings(box_margin_m=0.2, backward_horizon_s=0.0, forward_horizon_s=0.0,
                                   extrapolation_growth_mps=0.5))  # fmt: skip
    linker = TrackLinker(max_gap_s=3.0, gate_m=1.0, gate_mps=0.5)
    for k in range(3):  # track 1 walks along x at 1 m/s, then is lost at t = 0.2 s
        boxes.update([record(0.1 * k, 1, 0.1 * k)])
    far = boxes.update([record(2.2, 7, 2.2, y=5.0)])  # another object far off the predicted path
    assert linker.bridges(boxes.tracks, far) == []
    born = boxes.update([record(2.2, 2, 2.3)])  # found again 2 s later, 0.1 m off the prediction
    (bridge,) = linker.bridges(boxes.tracks, born)
    assert bridge.span_only and bridge.track_id < 0 and bridge.stamps == [int(0.2e9), int(2.2e9)]
    b, margin, valid = boxes.boxes_at(bridge, (np.array([0.1, 1.2, 2.2, 2.4]) * 1e9).astype(np.int64))
    assert valid.tolist() == [False, True, True, False]  # only over its span
    np.testing.assert_allclose(b[1, 0], 0.2 + (2.3 - 0.2) / 2)  # interpolated midway
    np.testing.assert_allclose(margin[1:3], [0.2 + 0.5 * 1.0, 0.2])  # grown towards the gap's middle
    # each lost track continues one new track only, and a track still reported continues none
    assert linker.bridges(boxes.tracks, boxes.update([record(2.3, 2, 2.3), record(2.3, 3, 2.4)])) == []


def test_the_mapper_cleans_the_gap_between_two_tracks_of_one_walker():
    """A walker along x at 1 m/s, points only on it; the tracker reports it as track 1 until
    t = 1 s and as track 2 from t = 2.5 s. Without a bridge the sweeps between keep the walker
    (horizons 0); with one they are cleaned, and a static post far away stays."""
    period = 0.1
    rng = np.random.default_rng(0)

    def sweep(k: int) -> tuple[np.ndarray, np.ndarray]:
        t = k * period
        body = np.column_stack(
            [t + rng.uniform(-0.2, 0.2, 60), rng.uniform(-0.2, 0.2, 60), rng.uniform(0.1, 1.6, 60)]
        )
        post = np.column_stack([np.full(20, 10.0), np.full(20, 10.0), np.linspace(0.1, 2.0, 20)])
        pts = np.vstack([body, post])
        return pts, np.full(len(pts), int(round(t * 1e9)), np.int64)

    def tracks(k: int) -> list[TrackedObject]:
        t = k * period
        if t <= 1.0 + 1e-9:
            return [record(t, 1, t)]
        if t >= 2.5 - 1e-9:
            return [record(t, 2, t)]
        return []

    base = dict(delay_sweeps=20, backward_horizon_s=0.0, forward_horizon_s=0.0, residual=False,
                mover_backward_horizon_s=None, mover_forward_horizon_s=None)  # fmt: skip
    for gap_s, expect in ((0.0, False), (3.0, True)):
        mapper = StaticMapper(MappingConfig(**base, bridge_max_gap_s=gap_s), voxel_m=0.2)
        labels = {}
        for k in range(35):
            pts, t = sweep(k)
            labels.update(mapper.add_sweep(k, pts, t, None, tracks(k), np.eye(4)))
        labels.update(mapper.finish())
        gap = np.concatenate([labels[k][:60] for k in range(13, 23)])  # t = 1.3 .. 2.2 s
        assert np.all(gap == MOVING) == expect and (np.mean(gap == STATIC) > 0.9) == (not expect)
        assert all(np.all(labels[k][60:] == STATIC) for k in labels)
