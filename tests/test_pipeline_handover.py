"""The detections' hand-over: the tracker at the operating score, the mapper down to the map's."""

from __future__ import annotations

import numpy as np

from rugslam.config import Config
from rugslam.pipeline import Pipeline
from rugslam.types import OTHER_CLASS_ID, Box3D, Detection, SemanticClass

PERSON = int(SemanticClass.PERSON)


def found() -> list[Detection]:
    def det(cls: int, score: float, x: float) -> Detection:
        return Detection(0, cls, score, Box3D(np.array([x, 0.0, 0.9]), np.array([0.6, 0.5, 1.7]), 0.0))

    scores = [(PERSON, 0.3), (PERSON, 0.6), (PERSON, 0.97), (OTHER_CLASS_ID, 0.5)]
    return [det(cls, score, x + 1.0) for x, (cls, score) in enumerate(scores)]


def pipeline(map_score: float | None, second_pass: float | None = None) -> Pipeline:
    cfg = Config.model_validate(
        {
            "detection": {"classifier": "pointnet"},
            "mapping": {"detection_min_score": map_score},
            "tracking": {"second_pass_min_score": second_pass},
        }
    )
    return Pipeline(cfg)


def test_the_tracker_keeps_its_score_and_the_map_gets_the_low_ones_in_map():
    p = pipeline(0.5)
    assert p.detector.min_score == 0.95 and p._lowest_score() == 0.5
    T = np.eye(4)
    T[:3, 3] = [10.0, 20.0, 0.0]
    T[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]  # 90 deg yaw
    tracked, low, boxes = p._hand_over(found(), T)
    assert low == []
    assert [(d.class_id, d.score) for d in tracked] == [(PERSON, 0.97), (OTHER_CLASS_ID, 0.5)]
    np.testing.assert_allclose(boxes[:, :2], [[10.0, 22.0], [10.0, 23.0], [10.0, 24.0]], atol=1e-12)
    np.testing.assert_allclose(boxes[:, 3], np.pi / 2)


def test_no_map_score_hands_everything_to_the_tracker_unchanged():
    p = pipeline(None)
    assert p._lowest_score() == p.detector.min_score
    dets = [d for d in found() if d.score >= 0.95 or d.class_id == OTHER_CLASS_ID]  # as detected
    tracked, low, boxes = p._hand_over(dets, np.eye(4))
    assert tracked == dets and low == [] and boxes is None


def test_the_second_pass_gets_the_scores_between_its_own_and_the_operating_one():
    p = pipeline(None, second_pass=0.5)
    assert p._lowest_score() == 0.5
    tracked, low, boxes = p._hand_over(found(), np.eye(4))
    assert [(d.class_id, d.score) for d in tracked] == [(PERSON, 0.97), (OTHER_CLASS_ID, 0.5)]
    assert [(d.class_id, d.score) for d in low] == [(PERSON, 0.6)]  # 0.3 is below both
    assert boxes is None
    assert pipeline(0.2, second_pass=0.5)._lowest_score() == 0.2
