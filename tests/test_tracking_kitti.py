"""The trackers and the KITTI evaluation on real KITTI sequences, and the CLI commands."""

from __future__ import annotations

import numpy as np
import pytest

from rugslam.cli import main
from rugslam.config import TrackingConfig, load_config
from rugslam.eval.kitti_tracking import KittiSequence, evaluate_class, load_sequences
from rugslam.io import kitti_tracking as kt
from rugslam.objects.tracking import Ab3dmotSettings, FrameDetections, FusionTracker
from rugslam.objects.tracking.kitti import track_kitti


def test_ground_truth_as_tracker_scores_perfectly(shared_data):
    gt = kt.read_objects(shared_data / "kitti_tracking/label_02/0000.txt")
    trk = gt.select(np.isin(gt.type, ["Car"]))
    r = evaluate_class([KittiSequence("0000", gt, trk)], "car")
    for c in (r.clear_2d, r.clear_3d):
        assert (c.fp, c.fn, c.idsw) == (0, 0, 0) and c.mota == pytest.approx(1.0)
    assert r.hota.hota == pytest.approx(1.0) and r.recall_avg.samota == pytest.approx(1.0)


def test_devkit_rules_count_switches_and_ignore_vans(shared_data):
    gt = kt.read_objects(shared_data / "kitti_tracking/label_02/0000.txt")
    cars = gt.select(gt.type == "Car")
    one = cars.track_id == cars.track_id[0]
    frames = np.sort(cars.frame[one])
    trk = cars.select(np.ones(len(cars), bool))
    # relabel the first car from its middle frame on: one identity switch, nothing else
    trk.track_id[one & (cars.frame >= frames[len(frames) // 2])] = 999
    vans = gt.select(gt.type == "Van")  # a tracker that reports the vans too is not penalised
    vans.type[:] = "Car"
    r = evaluate_class([KittiSequence("0000", gt, kt.KittiObjects.concat([trk, vans]))], "car")
    assert (r.clear_2d.idsw, r.clear_2d.fp, r.clear_2d.fn) == (1, 0, 0)
    assert r.clear_2d.mota == pytest.approx(1 - 1 / r.clear_2d.n_gt)


def _pinhole(xyz):
    """A 700 px focal-length camera looking along +x of a z-up frame (y left = image left)."""
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    uv = np.column_stack([600 - 700 * xyz[:, 1] / xyz[:, 0], 180 - 700 * xyz[:, 2] / xyz[:, 0]])
    return uv, xyz[:, 0] > 0.1


def _paper_rule() -> TrackingConfig:
    """The defaults, the car entry reporting as the paper (every supported frame, no image-only tracks)."""
    base = TrackingConfig()
    car = base.for_class("car").model_copy(
        update={"report_without_image": True, "image_birth_min_score": None, "report_min_score": None,
                "min_hits": 3, "max_coast": 5}  # fmt: skip
    )
    return base.model_copy(update={"classes": {**base.classes, "car": car}, "image_box_assignment": "paper"})


def test_fusion_lifecycle_birth_confirmation_death():
    cfg = _paper_rule()
    tracker = FusionTracker(cfg, _pinhole)
    box = np.array([[20.0, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5]])
    image = np.array([[530.0, 150.0, 670.0, 210.0]])  # around the projected box
    ids = []
    for k in range(12):
        moving = box.copy()
        moving[0, 0] += 1.0 * k  # 10 m/s at 10 Hz
        lidar = moving if k < 6 else np.zeros((0, 7))
        frame = FrameDetections(k * 100_000_000, lidar, np.ones(len(lidar)), np.full(len(lidar), 10))
        frame.image_boxes = image if k == 0 else np.zeros((0, 4))  # birth needs the image once
        ids.append(tracker.step(frame).ids.tolist())
    assert ids[0] == [1] and all(i == [1] for i in ids[:6])  # born, reported at start, kept
    assert all(i == [] for i in ids[6:])  # unsupported: not reported
    assert len(tracker.kf) == 0  # deleted after max_coast unsupported frames
    # the velocity it learned is the box's 10 m/s
    lidar_only = FusionTracker(cfg, None)
    for k in range(5):
        moving = box.copy()
        moving[0, 0] += 1.0 * k
        lidar_only.step(FrameDetections(k * 100_000_000, moving, np.ones(1), np.full(1, 10)))
    assert lidar_only.kf.velocity[0, 0] == pytest.approx(10.0, abs=1.0)


def test_fusion_without_image_support_gives_no_birth():
    tracker = FusionTracker(TrackingConfig(), _pinhole)
    frame = FrameDetections(0, np.array([[20.0, 0, 0, 0, 4, 2, 1.5]]), np.ones(1), np.full(1, 10))
    frame.image_boxes = np.zeros((0, 4))
    assert len(tracker.step(frame).ids) == 0 and len(tracker.kf) == 0


@pytest.mark.parametrize("method, extra", [("rugslam", []), ("rugslam", ["--no-camera"]), ("ab3dmot", [])])
def test_track_and_eval_commands_on_a_real_sequence(shared_data, tmp_path, capsys, method, extra):
    data = shared_data / "kitti_tracking"
    out = tmp_path / "out"
    args = [
        "track",
        "kitti",
        str(data),
        "-o",
        str(out),
        "--seqs",
        "0003",
        "--classes",
        "Car",
        "--method",
        method,
    ]
    assert main(args + extra) == 0
    rows = kt.read_objects(out / "0003.txt")
    assert len(rows) > 100 and set(rows.type) == {"Car"}
    assert len(set(zip(rows.frame.tolist(), rows.track_id.tolist(), strict=True))) == len(
        rows
    )  # ids unique per frame
    capsys.readouterr()
    assert main(["eval", "kitti-tracking", str(data / "label_02"), str(out), "--classes", "car"]) == 0
    table = capsys.readouterr().out
    assert "car" in table and "HOTA" in table
    r = evaluate_class(load_sequences(data / "label_02", out), "car")
    assert r.clear_3d.mota > 0.5 and r.hota.hota > 0.5  # a working tracker on real detections


def test_track_kitti_rejects_unknown_sequences(shared_data, tmp_path):
    with pytest.raises(kt.KittiFormatError, match="9999"):
        track_kitti(shared_data / "kitti_tracking", tmp_path, ["9999"])


def test_per_class_gates_and_lifecycle_follow_the_track_class(tmp_path):
    """car gate 3 m, pedestrian gate 1.5 m (the defaults): a 2 m jump is the same car, a new pedestrian."""
    cfg = TrackingConfig()
    names = {10: "car", 30: "pedestrian"}
    for cid, tracks in ((10, 1), (30, 2)):
        tracker = FusionTracker(cfg, None, names)
        for k, x in enumerate((10.0, 12.0)):
            box = np.array([[x, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5]])
            tracker.step(FrameDetections(k * 100_000_000, box, np.ones(1), np.full(1, cid)))
        assert len(tracker.kf) == tracks
    # lidar-only operation: the pedestrian gate is gate_3d_b_m_without_camera (1.0 m), a 1.2 m jump is new
    for project, tracks in ((lambda p: (np.full((len(p), 2), 100.0), np.ones(len(p), bool)), 1), (None, 2)):
        tracker = FusionTracker(cfg, project, names)
        for k, x in enumerate((10.0, 11.2)):
            box = np.array([[x, 0.0, 0.0, 0.0, 0.8, 0.6, 1.7]])
            tracker.step(FrameDetections(k * 100_000_000, box, np.ones(1), np.full(1, 30)))
        assert len(tracker.kf) == tracks
    # per-class deletion: a class with max_coast 1 is gone after one unsupported frame
    path = tmp_path / "c.yaml"
    path.write_text("tracking:\n  classes:\n    car:\n      max_coast: 1\n")
    quick = load_config(path).tracking
    assert quick.for_class("Car").lidar_birth_min_score == 4.0  # the rest of the car entry is kept
    assert quick.for_class("pedestrian").gate_3d_b_m == 1.5  # and the other entries too
    assert quick.for_class("cyclist") == quick.classes["default"]
    for cid, left in ((10, 0), (30, 1)):
        tracker = FusionTracker(quick, None, names)
        box = np.array([[10.0, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5]])
        tracker.step(FrameDetections(0, box, np.ones(1), np.full(1, cid)))
        tracker.step(FrameDetections(100_000_000, np.zeros((0, 7)), np.zeros(0), np.zeros(0, np.int64)))
        assert len(tracker.kf) == left
    assert Ab3dmotSettings.for_class(cfg, "Pedestrian") == Ab3dmotSettings("giou_3d", -0.4, 1, 4)
    assert Ab3dmotSettings.for_class(cfg, "Car") == Ab3dmotSettings("giou_3d", -0.2, 3, 2)
