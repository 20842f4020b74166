"""The fusion tracker's second pass (ByteTrack's): low-score detections keep tracks, start none."""

from __future__ import annotations

import numpy as np

from rugslam.config import TrackingConfig
from rugslam.objects.tracking.fusion import FusionTracker
from rugslam.types import FrameDetections, SemanticClass

PERSON = int(SemanticClass.PERSON)
PERIOD_NS = 100_000_000  # 10 Hz
PAPER_RULES = {PERSON: "default"}  # the paper's lifecycle (3 hits, every track reported)


def frame(k: int, xs: list[float], scores: list[float], low: list[bool] | None) -> FrameDetections:
    boxes = np.array([[x, 0.0, 0.9, 0.0, 0.6, 0.5, 1.7] for x in xs]).reshape(-1, 7)
    return FrameDetections(
        k * PERIOD_NS, boxes, np.array(scores, float), np.full(len(xs), PERSON, np.int64),
        low=None if low is None else np.array(low, bool),
    )  # fmt: skip


def run(second_pass: bool) -> list[list[int]]:
    """A person walking at 1 m/s in x, its score 0.9 but for frames 5-19 (0.6); a lone 0.6 far off.

    With the operating score 0.8 alone, the 0.6 detections never reach the tracker; with the
    second pass they come as low-score detections.
    """
    tracker = FusionTracker(TrackingConfig(), class_names=PAPER_RULES)
    ids = []
    for k in range(30):
        x = 5.0 + 0.1 * k
        doubted = 5 <= k < 20
        xs, scores, low = [x], [0.6 if doubted else 0.9], [doubted]
        if k % 2:  # something the classifier doubts, every other frame, where no track is
            xs, scores, low = [*xs, 30.0], [*scores, 0.6], [*low, True]
        if not second_pass:  # the operating score drops what it would call low
            keep = [i for i, is_low in enumerate(low) if not is_low]
            xs, scores, low = [xs[i] for i in keep], [scores[i] for i in keep], None
        report = tracker.step(frame(k, xs, scores, low))
        ids.append(report.ids.tolist())
    return ids


def test_low_score_detections_keep_the_track_measured_and_start_none():
    without, with_pass = run(False), run(True)
    # without: the track is unreported through the misses, dies, and the person comes back as a new id
    assert without[4] and all(ids == [] for ids in without[5:20])
    assert without[25] and without[25] != without[4]
    # with: one identity all through, reported (measured) in every doubted frame, and the far
    # doubtful detection never becomes a track
    assert all(ids == with_pass[4] for ids in with_pass[4:]), with_pass
    assert len({i for ids in with_pass for i in ids}) == 1


def test_no_low_mask_is_the_first_pass_alone():
    a, b = (FusionTracker(TrackingConfig(), class_names=PAPER_RULES) for _ in range(2))
    for k in range(8):
        f = frame(k, [5.0 + 0.1 * k], [0.9], None)
        g = frame(k, [5.0 + 0.1 * k], [0.9], [False])
        ra, rb = a.step(f), b.step(g)
        assert ra.ids.tolist() == rb.ids.tolist()
        np.testing.assert_array_equal(ra.boxes, rb.boxes)


def test_a_track_hidden_by_its_mean_score_is_held_back_for_the_map():
    """Lidar-only person tracks need a mean score of 0.8 in tracks.csv; the map still gets them."""
    tracker = FusionTracker(TrackingConfig())  # the person entry: 4 hits, mean score 0.8 lidar-only
    for k in range(8):
        report = tracker.step(frame(k, [5.0 + 0.1 * k, -6.0], [0.6, 0.9], None))
    assert len(report.ids) == 1 and abs(report.boxes[0, 0] + 6.0) < 0.05  # the 0.9 one, at x = -6 m
    held = tracker.held_back
    assert len(held.ids) == 1 and held.ids[0] != report.ids[0]
    np.testing.assert_allclose(held.boxes[0, :2], [5.7, 0.0], atol=0.05)
