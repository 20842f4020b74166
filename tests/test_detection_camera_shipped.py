"""rugslam's own camera detector: decoding, the shipped weights on a rendered sim image, bad files."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from sim_helpers import tiny_scenario

from rugslam.config import CameraDetectionConfig
from rugslam.io.weights import meta_path, save_weights
from rugslam.objects.detection.camera import ModelError, make_image_detector
from rugslam.objects.detection.camera.centernet import STRIDE, build_network, decode
from rugslam.objects.detection.camera.scoring import ImageScore, iou_2d
from rugslam.objects.detection.camera.shipped import DEFAULT_WEIGHTS
from rugslam.sim.simulator import build
from rugslam.types import SemanticClass


def shipped(**kw) -> CameraDetectionConfig:
    return CameraDetectionConfig(detector="shipped", **kw)


def test_decode_finds_a_peak_with_its_size_and_offset():
    heat = np.zeros((2, 30, 40), np.float32)
    heat[1, 10, 20] = 0.9
    heat[1, 10, 21] = 0.5  # a shoulder of the same peak, not a second object
    heat[0, 5, 5] = 0.2  # below the score
    size = np.zeros((2, 30, 40), np.float32)
    size[:, 10, 20] = np.log([5.0, 10.0])  # cells
    offset = np.zeros((2, 30, 40), np.float32)
    offset[:, 10, 20] = [0.5, 0.25]
    boxes, scores, classes = decode(heat, size, offset, min_score=0.3)
    assert classes.tolist() == [1] and scores.tolist() == pytest.approx([0.9])
    cx, cy = 20.5 * STRIDE, 10.25 * STRIDE
    np.testing.assert_allclose(boxes[0], [cx - 10, cy - 20, cx + 10, cy + 20], atol=1e-4)


def test_image_ap_counts_hits_misses_and_dont_cares():
    gt = np.array([[0, 0, 10, 20], [50, 50, 60, 70], [100, 100, 102, 104]], float)
    must = np.array([True, True, False])
    assert iou_2d(gt[:1], gt[:1])[0, 0] == pytest.approx(1.0)
    acc = ImageScore(0.5)
    det = np.array([[0, 0, 10, 19], [100, 100, 102, 104], [200, 200, 210, 210]], float)
    acc.add(det, np.array([0.9, 0.8, 0.7]), gt, must)  # a hit, a don't-care, a false positive
    assert acc.positives == 2
    assert acc.ap() == pytest.approx(0.5)  # one of two found, at precision 1
    assert acc.recall(0.5) == pytest.approx(0.5) and acc.false_positives_per_image(0.5) == pytest.approx(1.0)


def test_shipped_weights_find_the_pedestrian_in_a_rendered_image():
    """The 320 x 240 tiny camera (fx 190) sees what the 640 x 480 sim camera halved sees."""
    det = make_image_detector(shipped())
    meta = json.loads(meta_path(DEFAULT_WEIGHTS).read_text())
    # training scenarios only (one may be held out to choose the steps), never a test one
    training = {"sim03", "sim04", "sim05", "sim06", "sim07"}
    assert set(meta["trained_on"]) <= training and len(meta["trained_on"]) >= 4
    assert meta.get("held_out") in (None, *(training - set(meta["trained_on"])))
    assert DEFAULT_WEIGHTS.stat().st_size < 4e6
    sim = build(tiny_scenario(seed=3), duration_s=1.0)
    t = 0.5
    rendering = sim.camera.render(sim.world, sim.actors, sim.robot, t, 0)
    centres, yaws = sim.actors.boxes(np.array([t]))
    truth = sim.camera.visible_boxes(rendering, sim.actors, centres[0], yaws[0])[0]  # the leader
    assert truth is not None and truth[3] - truth[1] > 30  # a pedestrian well in view
    found = det.detect(rendering.image.data)
    persons = found.boxes[found.classes == int(SemanticClass.PERSON)]
    assert len(persons) and iou_2d(persons, truth[None]).max() >= 0.5
    assert found.scores.min() >= det.cfg.min_score


def test_missing_corrupt_or_mismatched_weights_are_one_line(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        make_image_detector(shipped(shipped_weights=str(tmp_path / "absent.pt")))
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    shutil.copy(meta_path(DEFAULT_WEIGHTS), meta_path(bad))
    with pytest.raises(ModelError, match="not a readable weights file"):
        make_image_detector(shipped(shipped_weights=str(bad)))
    # weights of another width than the JSON says
    other = tmp_path / "other.pt"
    meta = json.loads(meta_path(DEFAULT_WEIGHTS).read_text())
    save_weights(build_network(2, widths=(8, 8, 8, 8, 8), neck=8), meta, other)
    with pytest.raises(ModelError, match="do not fit the network"):
        make_image_detector(shipped(shipped_weights=str(other)))
    meta_path(other).write_text("{")
    with pytest.raises(ModelError, match="malformed"):
        make_image_detector(shipped(shipped_weights=str(other)))
