"""Oriented-box IoU / GIoU, KITTI box conversions and the Kalman bank."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from rugslam.geometry import wrap_angle
from rugslam.io import kitti_tracking as kt
from rugslam.objects.tracking.boxes import corners_3d, giou_3d, iou_3d
from rugslam.objects.tracking.kalman import KalmanBank


def test_iou_and_giou_of_known_configurations():
    a = np.array([[0, 0, 0, 0, 4, 2, 1.5]])
    b = np.array([[1, 0, 0, 0, 4, 2, 1.5], [0, 0, 0, np.pi / 2, 4, 2, 1.5], [10, 0, 0, 0, 4, 2, 1.5]])
    assert iou_3d(a, b)[0] == pytest.approx([0.6, 1 / 3, 0.0])
    # crossed boxes: the hull is an octagon of area 14, union 12 -> 1/3 - 2/14
    # 6 m gap: hull 14 x 2 = 28, union 16 -> -12/28
    assert giou_3d(a, b)[0] == pytest.approx([0.6, 1 / 3 - 2 / 14, -12 / 28])
    half_up = np.array([[0, 0, 0.75, 0, 4, 2, 1.5]])  # shifted half its height
    assert iou_3d(a, half_up)[0, 0] == pytest.approx(1 / 3)


def test_kitti_box_conversion_round_trip_and_projection(shared_data):
    root = shared_data / "kitti_tracking"
    det = kt.read_lidar_detections(root / "detections/pointrcnn_3d/Car/0000.txt", "Car")
    ground = kt.camera_to_ground(det.dims, det.loc, det.rotation_y)
    dims, loc, ry = kt.ground_to_camera(ground)
    assert np.allclose(dims, det.dims) and np.allclose(loc, det.loc)
    assert np.allclose(wrap_angle(ry - det.rotation_y), 0, atol=1e-9)
    # the detector's own 2D boxes are its 3D boxes projected with P2 (and clipped to the image)
    calib = kt.read_calib(root / "calib/0000.txt")
    uv, front = calib.project_camera(corners_3d(ground[:20]).reshape(-1, 3) @ kt.R_GROUND_CAM)
    uv = uv.reshape(-1, 8, 2)
    box = np.column_stack([uv.min(1), uv.max(1)])
    box[:, [0, 2]] = np.clip(box[:, [0, 2]], 0, 1241)
    box[:, [1, 3]] = np.clip(box[:, [1, 3]], 0, 374)
    assert front.all() and np.abs(box - det.box2d[:20]).max() < 0.05


def test_kalman_bank_matches_filterpy():
    bank = KalmanBank(3, 3, p0=[10] * 3 + [100] * 3, q=[0.1] * 3 + [0.01] * 3, r=[0.5] * 3)
    kf = KalmanFilter(6, 3)
    kf.F = np.eye(6)
    kf.F[:3, 3:] = np.eye(3) * 0.1
    kf.H = np.eye(3, 6)
    kf.P = np.diag([10.0] * 3 + [100.0] * 3)
    kf.Q = np.diag([0.1] * 3 + [0.01] * 3) * 0.1
    kf.R = np.eye(3) * 0.5
    bank.add(np.zeros((2, 3)))
    rng = np.random.default_rng(0)
    for k in range(6):
        z = rng.normal(size=3) + k
        bank.predict(0.1)
        kf.predict()
        bank.update(np.array([1]), z[None])
        kf.update(z)
    assert np.allclose(bank.x[1], kf.x.ravel()) and np.allclose(bank.P[1], kf.P)
    assert np.allclose(bank.x[0, :3], 0.0)  # the other filter only predicted


def test_bad_kitti_files_are_clear_errors(tmp_path):
    bad = tmp_path / "0000.txt"
    bad.write_text("0 1 Car 0 0\n")
    with pytest.raises(kt.KittiFormatError, match="17 or 18"):
        kt.read_objects(bad)
    bad.write_text("P2: 1 2 3\n")
    with pytest.raises(kt.KittiFormatError, match="P2"):
        kt.read_calib(bad)
    with pytest.raises(kt.KittiFormatError, match="no calib"):
        kt.find_sequences(tmp_path)
