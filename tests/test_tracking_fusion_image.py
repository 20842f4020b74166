"""The fusion tracker's image options beyond the paper: image-only tracks, image-supported reports."""

from __future__ import annotations

import numpy as np
import pytest

from rugslam.config import TrackingConfig
from rugslam.objects.tracking import FrameDetections, FusionTracker
from rugslam.objects.tracking.projection import projected_box2d

NAMES = {10: "car"}


def _pinhole(xyz):
    """A 700 px focal-length camera looking along +x of a z-up frame (y left = image left)."""
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    uv = np.column_stack([600 - 700 * xyz[:, 1] / xyz[:, 0], 180 - 700 * xyz[:, 2] / xyz[:, 0]])
    return uv, xyz[:, 0] > 0.1


#: The paper's rule for the options under test (the KITTI car defaults use them).
PAPER = {"report_without_image": True, "image_birth_min_score": None, "report_min_score": None}


def _cfg(**car) -> TrackingConfig:
    base = TrackingConfig()
    entry = base.for_class("car").model_copy(update={**PAPER, **car})
    return base.model_copy(update={"classes": {**base.classes, "car": entry}})


def _frame(k, lidar, image):
    lidar = np.asarray(lidar, float).reshape(-1, 7)
    f = FrameDetections(k * 100_000_000, lidar, np.full(len(lidar), 5.0), np.full(len(lidar), 10, np.int64))
    f.image_boxes = np.asarray(image, float).reshape(-1, 4)
    f.image_scores = np.full(len(f.image_boxes), 0.9)
    return f


CAR = np.array([20.0, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5])
IMAGE = projected_box2d(CAR[None], _pinhole, 1242, 375)  # the image detector's box of it


def test_image_only_track_hands_its_id_to_the_lidar_instance():
    tracker = FusionTracker(_cfg(image_birth_min_score=0.5, min_hits=2), _pinhole, NAMES, image_class=10)
    ids = []
    for k in range(8):
        lidar = CAR if k >= 4 else np.zeros((0, 7))  # the lidar detector sees it from frame 4 on
        rep = tracker.step(_frame(k, lidar, IMAGE))
        ids.append(rep.ids.tolist())
        if k >= 4:
            assert np.isfinite(rep.boxes).all()  # measured by lidar: a real 3D box
        elif rep.ids.size:
            assert np.isnan(rep.boxes).all()  # image-only: no 3D box, its image box
            assert np.allclose(rep.box2d, IMAGE)
    assert ids[0] == [1] and all(i == [1] for i in ids[1:])  # one identity throughout
    # without the option (the paper's rule) nothing is tracked until the lidar sees it
    paper = FusionTracker(_cfg(min_hits=2), _pinhole, NAMES, image_class=10)
    assert [paper.step(_frame(k, np.zeros((0, 7)), IMAGE)).ids.size for k in range(4)] == [0, 0, 0, 0]


def test_report_without_image_off_drops_frames_the_image_does_not_support():
    for flag, expected in ((True, 1), (False, 0)):
        tracker = FusionTracker(_cfg(report_without_image=flag, min_hits=1), _pinhole, NAMES)
        tracker.step(_frame(0, CAR, IMAGE))
        rep = tracker.step(_frame(1, CAR, np.zeros((0, 4))))  # lidar only in a camera frame
        assert rep.ids.size == expected


def test_iou_assignment_gives_the_box_to_the_car_it_covers():
    """A front car and one behind it, to the right; the front car's image box, centre nearer the rear car."""
    front = np.array([10.0, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5])
    rear = np.array([30.0, -1.0, 0.0, 0.0, 4.0, 2.0, 1.5])
    both = np.vstack([front, rear])
    proj = projected_box2d(both, _pinhole, 1242, 375)
    shifted = proj[0] + np.array([25.0, 0.0, 25.0, 0.0])  # centre 25 px right: near the rear car's
    got = {}
    for mode in ("paper", "iou"):
        cfg = _cfg(min_hits=1, lidar_birth_min_score=0.0).model_copy(update={"image_box_assignment": mode})
        tracker = FusionTracker(cfg, _pinhole, NAMES)
        tracker.step(_frame(0, both, proj))
        rep = tracker.step(_frame(1, both, shifted[None]))
        near = int(np.argmin(rep.boxes[:, 0]))  # the front car's row
        got[mode] = np.allclose(rep.box2d[near], shifted)
    assert got == {"paper": False, "iou": True}


def test_report_min_score_hides_tracks_whose_detections_score_low_on_average():
    reported = {}
    for threshold in (None, 4.0, 6.0):  # the detections score 5
        tracker = FusionTracker(_cfg(report_min_score=threshold, min_hits=1), _pinhole, NAMES)
        reported[threshold] = [tracker.step(_frame(k, CAR, IMAGE)).ids.size for k in range(3)]
    assert reported == {None: [1, 1, 1], 4.0: [1, 1, 1], 6.0: [0, 0, 0]}


def test_a_box_another_tracks_3d_box_covers_is_not_kept_by_a_track_whose_own_does_not():
    """Far car A is measured by lidar but its image box is missed; car B beside it is seen in the image.

    A's p_pre is within the pixel gate of B's box, so A reports it (a wrong owner). When the lidar
    starts measuring B, B's projected 3D box covers the box: with ``image_box_min_own_iou`` it goes
    to B at once; without it A keeps it (its last box), and B is not reported.
    """
    a = np.array([40.0, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5])
    b = np.array([40.0, -3.0, 0.0, 0.0, 4.0, 2.0, 1.5])
    box_b = projected_box2d(b[None], _pinhole, 1242, 375)
    owner = {}
    for min_own in (None, 0.3):
        cfg = _cfg(min_hits=1, lidar_birth_min_score=4.0, report_without_image=False,
                   image_box_min_own_iou=min_own, image_link=False, matching="max_weight")  # fmt: skip
        tracker = FusionTracker(cfg, _pinhole, NAMES)
        tracker.step(_frame(0, a, box_b))  # A born (B's box is beyond the lidar-image gate)
        for k in (1, 2):
            rep = tracker.step(_frame(k, a, box_b))
            assert rep.ids.tolist() == [1] and np.allclose(rep.box2d, box_b)  # A, with B's box
        rep = tracker.step(_frame(3, np.vstack([a, b]), box_b))
        holder = rep.ids[np.flatnonzero((rep.box2d == box_b).all(axis=1))].tolist()
        owner[min_own] = holder
    assert owner == {None: [1], 0.3: [2]}


def test_image_link_keeps_the_id_when_the_lidar_depth_jumps_past_the_gate():
    """A car tracked at 20 m; its lidar box jumps 5 m in depth (beyond the 3 m gate), its image box stays."""
    far = CAR + np.array([5.0, 0, 0, 0, 0, 0, 0])
    ids = {}
    for link in (False, True):
        cfg = _cfg(min_hits=1, lidar_birth_min_score=4.0, report_without_image=False, image_link=link,
                   image_box_min_own_iou=None)  # fmt: skip
        tracker = FusionTracker(cfg, _pinhole, NAMES)
        for k in range(3):
            tracker.step(_frame(k, CAR, IMAGE))
        rep = tracker.step(_frame(3, far, IMAGE))
        one = rep.ids == 1
        ids[link] = (rep.ids.tolist(), len(tracker.kf), float(rep.boxes[one, 0][0]) if one.any() else None)
    # linked: the detection measured track 1 (its centre moves towards 25 m), no second track
    assert ids[True][:2] == ([1], 1) and ids[True][2] > 22.0
    # not linked: a duplicate is born on the detection, track 1 coasts on at 20 m
    assert ids[False][1] == 2 and ids[False][2] == pytest.approx(20.0, abs=0.5)


def test_a_track_occluded_in_a_crowd_is_reported_through_its_missed_image_boxes():
    """Car B drives 10 m behind car A, half hidden; from frame 3 on the image detector misses B.

    With ``report_occluded_frames`` 2, B is still reported, with its projected 3D box, in the two
    camera frames after its last image box (its projection overlaps A's box), then no more; with 0
    (the paper's image-supported frames) it drops at once. Car C, alone, is never bridged.
    """
    a = CAR
    b = np.array([30.0, 1.0, 0.0, 0.0, 4.0, 2.0, 1.5])
    c = np.array([25.0, -8.0, 0.0, 0.0, 4.0, 2.0, 1.5])
    box = {k: projected_box2d(x[None], _pinhole, 1242, 375)[0] for k, x in zip("abc", (a, b, c), strict=True)}
    seen = {}
    for frames in (0, 2):
        cfg = _cfg(min_hits=1, lidar_birth_min_score=4.0, report_without_image=False,
                   report_occluded_frames=frames)  # fmt: skip
        tracker = FusionTracker(cfg, _pinhole, NAMES)
        lidar = np.vstack([a, b, c])
        for k in range(3):
            tracker.step(_frame(k, lidar, np.vstack([box["a"], box["b"], box["c"]])))
        reported = []
        for k in range(3, 7):
            rep = tracker.step(_frame(k, lidar, box["a"][None]))  # only A's box is detected
            reported.append(sorted(rep.ids.tolist()))
            if 2 in rep.ids:  # B's reported image box is its projected 3D box
                assert np.allclose(rep.box2d[rep.ids == 2][0], box["b"], atol=1.0)
        seen[frames] = reported
    assert seen[0] == [[1]] * 4
    assert seen[2] == [[1, 2], [1, 2], [1], [1]]
