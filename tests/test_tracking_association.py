"""Gated Hungarian matching: the paper's rule (most pairs first) against max-weight; the young-track pass."""

from __future__ import annotations

import numpy as np

from rugslam.config import TrackingConfig
from rugslam.objects.tracking import FrameDetections, FusionTracker
from rugslam.objects.tracking.association import gated_assignment, gated_matching

#: Track A is 0.1 m from detection x and 1.8 m from y; track B is 1.9 m from x only (gate 2 m).
CROWD = np.array([[0.1, 1.8], [1.9, np.inf]])


def test_max_weight_keeps_one_close_pair_where_the_paper_takes_two_far_ones():
    rows, cols = gated_matching(CROWD, 2.0)  # the paper's: two matches, both nearly at the gate
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [(0, 1), (1, 0)]
    rows, cols = gated_matching(CROWD, 2.0, np.array([True, True]))
    assert list(zip(rows.tolist(), cols.tolist(), strict=True)) == [(0, 0)]
    # per row: B keeps the paper's rule, so its match counts first and A takes y again
    rows, cols = gated_matching(CROWD, 2.0, np.array([True, False]))
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [(0, 1), (1, 0)]


def test_paper_rows_match_as_gated_assignment():
    rng = np.random.default_rng(3)
    for _ in range(20):
        cost = rng.uniform(0, 3, (6, 5))
        a = gated_assignment(cost, 1.5)
        b = gated_matching(cost, 1.5, np.zeros(6, bool))
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def _fast_car_ids(speed_mps: float | None) -> list[list[int]]:
    """Ids reported for one car passing at 40 m/s (4 m a frame, beyond the 3 m gate), lidar only."""
    base = TrackingConfig()
    update = {"min_hits": 1, "min_hits_without_camera": None, "new_track_max_speed_mps": speed_mps}
    car = base.for_class("car").model_copy(update=update)
    cfg = base.model_copy(update={"classes": {**base.classes, "car": car}})
    tracker = FusionTracker(cfg, None, {10: "car"})
    out = []
    for k in range(6):
        box = np.array([[50.0 - 4.0 * k, 3.0, 0.0, 0.0, 4.0, 2.0, 1.5]])
        rep = tracker.step(FrameDetections(k * 100_000_000, box, np.array([5.0]), np.array([10])))
        out.append(rep.ids.tolist())
    return out


def test_young_pass_keeps_a_fast_object_on_one_track():
    with_pass = _fast_car_ids(50.0)
    assert all(ids == [1] for ids in with_pass)
    # the paper's rule: the new track's velocity is zero, so the car is born again each frame
    paper = _fast_car_ids(None)
    assert len({i for ids in paper for i in ids}) == 6


def test_lidar_only_operation_confirms_with_its_own_hits():
    """min_hits_without_camera: without a camera a track born late is reported from its second hit."""
    base = TrackingConfig()
    seen = {}
    for without in (None, 2):
        car = base.for_class("car").model_copy(update={"min_hits": 1, "min_hits_without_camera": without})
        tracker = FusionTracker(
            base.model_copy(update={"classes": {**base.classes, "car": car}}), None, {10: "car"}
        )
        box = np.array([[20.0, 3.0, 0.0, 0.0, 4.0, 2.0, 1.5]])
        counts = []
        for k in range(6):
            lidar = box if k >= 3 else np.zeros((0, 7))  # appears after the first frames
            rep = tracker.step(
                FrameDetections(k * 100_000_000, lidar, np.ones(len(lidar)), np.full(len(lidar), 10))
            )
            counts.append(rep.ids.size)
        seen[without] = counts
    assert seen == {None: [0, 0, 0, 1, 1, 1], 2: [0, 0, 0, 0, 1, 1]}
