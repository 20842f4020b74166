"""Merging split clusters: a trolley seen as a basket and a floating handle becomes one trolley."""

from __future__ import annotations

import numpy as np
from test_detection_clusters import box_surface

from rugslam.config import DetectionConfig
from rugslam.objects.detection.classifier import CLASS_NAMES, ClusterClassifier
from rugslam.objects.detection.clusters import FEATURE_NAMES, N_FEATURES
from rugslam.objects.detection.lidar import LidarDetector
from rugslam.objects.detection.merge import candidate_pairs

TROLLEY = CLASS_NAMES.index("trolley")


def _length_says_trolley() -> ClusterClassifier:
    """A classifier that calls a cluster a trolley when its box is about 1.2 m long (else clutter)."""
    w = np.zeros((len(CLASS_NAMES), N_FEATURES))
    w[TROLLEY, FEATURE_NAMES.index("length_m")] = 10.0
    b = np.array([-100.0, -10.0, 0.0])  # clutter unless length > 1 m
    return ClusterClassifier(
        [(w, b)], np.zeros(N_FEATURES), np.ones(N_FEATURES), CLASS_NAMES,
        {"person": np.array([0.6, 0.35, 1.75]), "trolley": np.array([1.2, 0.7, 1.0])},
    )  # fmt: skip


class _FlatGround:
    """Ground at z = 0 of the sensor frame: heights are z, nothing is ground."""

    def segment(self, xyz):
        from types import SimpleNamespace

        return SimpleNamespace(height=xyz[:, 2].copy(), ground=np.zeros(len(xyz), bool))


def _trolley_front_view(x0: float) -> np.ndarray:
    """A basket (0.8 x 0.7, 0.2-0.75 m) and, 0.5 m behind it, a handle top (0.8-1.0 m): no contact."""
    basket = box_surface(np.array([x0, 0.0]), (0.8, 0.7, 0.55), 0.0, n=600, seed=1)
    basket[:, 2] += 0.2
    handle = box_surface(np.array([x0 + 0.95, 0.0]), (0.1, 0.7, 0.2), 0.0, n=150, seed=2)
    handle[:, 2] += 0.8
    return np.vstack([basket, handle])


def _detector(merge: bool) -> LidarDetector:
    det = LidarDetector(DetectionConfig(merge_splits=merge), _length_says_trolley())
    det.ground = _FlatGround()
    return det


def test_a_split_trolley_is_merged_and_its_points_relabelled():
    xyz = np.vstack([_trolley_front_view(8.0), box_surface(np.array([8.0, 6.0]), (0.3, 0.3, 1.0), 0.0)])
    plain = _detector(False).detect_clusters(xyz)
    assert len(plain) == 3 and not np.any(np.argmax(plain.probs, 1) == TROLLEY)  # two parts + a post
    found = _detector(True).detect_clusters(xyz)
    assert len(found) == 2
    t = int(np.argmax(found.probs[:, TROLLEY]))
    assert found.probs[t, TROLLEY] > 0.5 and found.counts[t] == 750
    assert np.all(found.labels[:750] == t)
    assert set(found.labels[750:].tolist()) == {1 - t, -1}  # the post (its points under 0.1 m: none)
    # the merged box spans basket and handle: 8.0 - 0.4 .. 8.95 + 0.05 along x
    assert abs(found.boxes[t, 0] - 8.3) < 0.05


def test_far_apart_or_oversized_pairs_are_no_candidates():
    boxes = np.array(
        [[5.0, 0, 0.5, 0, 0.8, 0.6, 1.0], [5.9, 0, 0.9, 0, 0.2, 0.6, 0.4], [9.0, 0, 0.5, 0, 0.8, 0.6, 1.0],
         [10.0, 0.3, 1.0, 0, 1.4, 0.9, 2.0]]
    )  # fmt: skip
    a, b = candidate_pairs(boxes, 1.2, (1.5, 1.0, 2.1))
    # 0-1 close and small together; 2-3 close (1 m) but their corners span 2.1 m; 0-2 too far apart
    assert list(zip(a.tolist(), b.tolist(), strict=True)) == [(0, 1)]
