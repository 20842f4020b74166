"""Tracking on a short simulated recording: the truth reader and camera, perfect detections, both trackers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rugslam.config import SimDetectorConfig, TrackingConfig
from rugslam.eval import mot
from rugslam.eval.tracking_sim import score
from rugslam.geometry import transform_boxes
from rugslam.objects.detection import SimDetector, read_truth
from rugslam.objects.detection.sim_detections import perfect
from rugslam.objects.tracking import boxes as bx
from rugslam.objects.tracking.sim import track_ab3dmot, track_fusion
from rugslam.sim.record import record
from rugslam.types import DYNAMIC_CLASSES
from tests.sim_helpers import tiny_scenario


@pytest.fixture(scope="module")
def truth(tmp_path_factory) -> Path:
    """A 4 s recording of the tiny scenario with a coarse lidar (40 sweeps, about 20 s to record)."""
    out = tmp_path_factory.mktemp("sim") / "run"
    record(tiny_scenario(seed=3, duration_s=4.0, beams=32, columns=900), out, progress=False)
    return read_truth(out / "ground_truth")


def test_truth_camera_reproduces_the_simulators_image_boxes(truth):
    o, cam = truth.objects, truth.camera
    project = cam.projector()
    checked = 0
    for k in range(len(truth)):
        sel = (o.frame == k) & o.visible
        T_lidar_map = np.linalg.inv(truth.T_map_lidar[k])
        corners = bx.corners_3d(o.boxes[sel]).reshape(-1, 3) @ T_lidar_map[:3, :3].T + T_lidar_map[:3, 3]
        uv, front = project(corners)
        uv, whole = uv.reshape(-1, 8, 2), front.reshape(-1, 8).all(axis=1)
        box = np.column_stack([uv.min(1), uv.max(1)])
        box[:, [0, 2]] = np.clip(box[:, [0, 2]], 0, cam.width - 1)
        box[:, [1, 3]] = np.clip(box[:, [1, 3]], 0, cam.height - 1)
        assert np.allclose(box[whole], o.box2d[sel][whole], atol=0.02)  # csv rounds to 0.01 px
        checked += int(whole.sum())
    assert checked > 10


def test_perfect_detections_are_the_truth_in_the_lidar_frame(truth):
    o = truth.objects
    frames = SimDetector(perfect()).detect(truth)
    assert len(frames) == len(truth) == 40
    for f in frames:
        rows = np.flatnonzero((o.frame == f.frame) & (o.lidar_points > 0))
        fd = f.frame_detections()
        assert np.allclose(transform_boxes(fd.boxes, f.T_map_lidar)[:, :3], o.boxes[rows, :3], atol=1e-9)
        assert f.lidar_source.tolist() == o.ids[rows].tolist()
        assert f.image_source.tolist() == o.ids[(o.frame == f.frame) & o.visible].tolist()


def test_fusion_tracker_on_perfect_detections_scores_above_095(truth):
    frames = SimDetector(perfect()).detect(truth)
    s = score(truth, track_fusion(TrackingConfig(), truth, frames))
    assert s.paper.num_gt > 80
    assert s.paper.mota > 0.95 and s.paper.oca == 1.0 and s.paper.motp < 0.05  # metres
    assert s.clear.idsw == 0 and s.clear.fp == 0
    ab = score(truth, track_ab3dmot(TrackingConfig(), frames, [int(c) for c in DYNAMIC_CLASSES]))
    assert ab.paper.mota > 0.9 and ab.paper.oca == 1.0


def test_noisy_detections_cost_accuracy_but_keep_tracks(truth):
    frames = SimDetector(SimDetectorConfig(seed=1)).detect(truth)
    s = score(truth, track_fusion(TrackingConfig(), truth, frames))
    clean = score(truth, track_fusion(TrackingConfig(), truth, SimDetector(perfect()).detect(truth)))
    assert 0.5 < s.paper.mota < clean.paper.mota and s.paper.motp > clean.paper.motp


def test_frames_without_ground_truth_count_their_tracks_as_false_positives():
    frames = [
        mot.FrameDistances(np.zeros(0, np.int64), np.array([7]), np.zeros((0, 1))),
        mot.FrameDistances(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 0))),
        mot.FrameDistances(np.array([1]), np.array([7]), np.array([[0.2]])),
    ]
    c = mot.clear_mot(frames)
    assert (c.fp, c.fn, c.matches) == (1, 0, 1) and c.motp == pytest.approx(0.2)
