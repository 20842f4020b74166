"""Objects in one lidar sweep: ground removal, clusters, boxes, a learned class per cluster.

``LidarDetector(cfg.detection).detect(xyz, stamp_ns)`` returns person and trolley
:class:`~rugslam.types.Detection` records with boxes in the lidar frame. Clusters the
classifier calls static clutter (trunks, bushes, rocks) are not returned. The boxes of
classified objects are completed with their class's size prior: a lidar sees one side of an
object, so where the observed extent is smaller than the prior the box grows away from the
sensor (the hidden side), which keeps the centre where the object is.

Class-agnostic movers ("other"): :meth:`LidarDetector.detect_clusters` also returns every
cluster's box; whoever knows the static map and the motion between sweeps decides which of
them moved and passes that to :func:`other_detections`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.config import DetectionConfig
from rugslam.objects.detection.classifier import (
    CLASS_NAMES,
    SHIPPED_WEIGHTS,
    ClusterClassifier,
    load_classifier,
)
from rugslam.objects.detection.clusters import Clusters, cluster_features, cluster_point_sets, cluster_points
from rugslam.objects.detection.ground import LocalGround, PatchworkGround, make_ground
from rugslam.objects.detection.merge import merge_split_clusters
from rugslam.types import OTHER_CLASS_ID, Box3D, Detection, SemanticClass

#: Detector class name of each output class id (the CSV's ``class`` column).
CLASS_OF_ID = {
    int(SemanticClass.PERSON): "person",
    int(SemanticClass.TROLLEY): "trolley",
    OTHER_CLASS_ID: "other",
}
Ground = LocalGround | PatchworkGround
#: m, a box top this close below the lidar's highest beam (at the box's range) is cut by it
CEILING_MARGIN_M = 0.15
_SEMANTIC = {"person": int(SemanticClass.PERSON), "trolley": int(SemanticClass.TROLLEY)}


@dataclass
class SweepClusters:
    """Every cluster of one sweep with its class probabilities (lidar frame)."""

    boxes: np.ndarray  # (C, 7) x, y, z, yaw, l, w, h (m, rad); completed for person / trolley
    probs: np.ndarray  # (C, K) classifier probabilities in CLASS_NAMES order (clutter: K-1)
    counts: np.ndarray  # (C,) points per cluster
    labels: np.ndarray  # (N,) cluster of each input point, -1 = none (ground, canopy, far, small)

    def __len__(self) -> int:
        return int(self.counts.shape[0])


def complete_boxes(boxes: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """Grow boxes (C, 7) to at least a size prior (3,) (l >= w, h), away from the sensor at the origin.

    The prior's length goes to whichever footprint axis it fits with less excess (a person
    seen from its side shows its width as the longer side).
    """
    out = boxes.copy()
    if len(out) == 0:
        return out
    lo, wo = out[:, 4], out[:, 5]
    excess_a = np.maximum(lo - prior[0], 0) + np.maximum(wo - prior[1], 0)
    excess_b = np.maximum(lo - prior[1], 0) + np.maximum(wo - prior[0], 0)
    swap = excess_b < excess_a
    target_l = np.where(swap, prior[1], prior[0])
    target_w = np.where(swap, prior[0], prior[1])
    c, s = np.cos(out[:, 3]), np.sin(out[:, 3])
    axes = (np.stack([c, s], -1), np.stack([-s, c], -1))
    centre = out[:, :2].copy()
    for col, target, axis in ((4, target_l, axes[0]), (5, target_w, axes[1])):
        grow = np.maximum(target - out[:, col], 0.0)
        away = np.sign(np.sum(axis * centre, axis=1))  # the hidden side faces away from the sensor
        out[:, :2] += (grow / 2 * np.where(away == 0, 1.0, away))[:, None] * axis
        out[:, col] += grow
    # keep length >= width
    turn = out[:, 5] > out[:, 4]
    out[turn, 3] = (out[turn, 3] + np.pi) % np.pi - np.pi / 2
    out[turn, 4], out[turn, 5] = out[turn, 5].copy(), out[turn, 4].copy()
    return out


def complete_heights(boxes: np.ndarray, height: float, ceiling_tan: float | None) -> np.ndarray:
    """Grow boxes (C, 7) (lidar frame, sensor at the origin) lower than ``height`` m to it.

    A lidar sees an object's top best: what it misses is the lower part, behind a bush, a bump
    or the crest of a slope (and the ground surface under the object, bridged from its lowest
    point, then lies too high). So a box grows down from its top, unless its top is at the
    lidar's highest beam (``ceiling_tan``, tan of its elevation; None = unknown), where the top
    is what is cut: then it grows up from its floor.
    """
    out = boxes.copy()
    grow = np.maximum(height - out[:, 6], 0.0)
    top = out[:, 2] + out[:, 6] / 2
    at_ceiling = (
        np.zeros(len(out), bool)
        if ceiling_tan is None
        else top >= np.hypot(out[:, 0], out[:, 1]) * ceiling_tan - CEILING_MARGIN_M
    )
    out[:, 2] += np.where(at_ceiling, grow / 2, -grow / 2)
    out[:, 6] += grow
    return out


def ceiling_tangent(xyz: np.ndarray) -> float | None:
    """tan of the highest elevation among the points (N, 3) farther than 2 m (None if none).

    The detector hands it the sweep's clustered points (up to ``max_height_m`` above the
    ground): trunks and bushes near the sensor reach its highest beam, so their top is where
    that beam is. With nothing tall nearby the estimate falls short of the beam, and more short
    boxes count as cut at the top (they then grow up, as the box's seen floor says)."""
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    far = r > 2.0
    return float(np.max(xyz[far, 2] / r[far])) if far.any() else None


class LidarDetector:
    """Person and trolley boxes from one deskewed sweep in the lidar frame (see the module doc)."""

    def __init__(
        self, cfg: DetectionConfig | None = None, classifier: ClusterClassifier | None = None
    ) -> None:
        self.cfg = cfg or DetectionConfig()
        self.ground = make_ground(self.cfg)
        self.classifier = classifier or load_classifier(
            self.cfg.weights if self.cfg.weights is not None else SHIPPED_WEIGHTS[self.cfg.classifier]
        )
        #: least probability of a reported detection: the config's, else the weights' own
        self.min_score = self.cfg.min_score if self.cfg.min_score is not None else self.classifier.min_score

    def detect(self, xyz: np.ndarray, stamp_ns: int, min_score: float | None = None) -> list[Detection]:
        """Detections of points (N, 3) m in the lidar frame of the sweep starting at ``stamp_ns``,
        scoring at least ``min_score`` (default: the operating ``self.min_score``)."""
        found = self.detect_clusters(xyz)
        return detections_of(found, stamp_ns, self.min_score if min_score is None else min_score)

    def detect_clusters(self, xyz: np.ndarray) -> SweepClusters:
        """Every cluster of a sweep: boxes, class probabilities, point counts and point labels."""
        sweep = cluster_sweep(xyz, self.ground, self.cfg)
        clusters = sweep.clusters
        k = len(CLASS_NAMES)
        probs = np.zeros((len(clusters), k))
        probs[:, k - 1] = 1.0  # clutter unless the classifier says otherwise
        # clusters larger than any actor are clutter without asking (many of a forest's clusters)
        small = np.max(clusters.boxes[:, 4:6], axis=1, initial=0.0) <= self.cfg.max_footprint_m
        if np.any(small):
            probs[small] = self._classify(sweep, sweep.order, clusters, np.flatnonzero(small))
        boxes, counts, labels = clusters.boxes, clusters.counts, clusters.labels
        if self.cfg.merge_splits:
            merged = merge_split_clusters(
                sweep.xyz, sweep.height, sweep.order, clusters, probs,
                lambda order, hyp, which: self._classify(sweep, order, hyp, which),
                [CLASS_NAMES.index(n) for n in _SEMANTIC], self.min_score,
                self.cfg.merge_max_distance_m, self.cfg.merge_max_size_m,
            )  # fmt: skip
            boxes, probs, counts, labels = merged.boxes, merged.probs, merged.counts, merged.labels
        boxes = boxes.copy()
        cls = np.argmax(probs, axis=1)
        ceiling = ceiling_tangent(sweep.xyz) if self.cfg.complete_height else None
        for c, name in enumerate(CLASS_NAMES):
            prior = self.classifier.size_prior.get(name)
            if prior is not None and name in _SEMANTIC:
                boxes[cls == c] = complete_boxes(boxes[cls == c], prior)
                if self.cfg.complete_height:
                    boxes[cls == c] = complete_heights(boxes[cls == c], float(prior[2]), ceiling)
        point_labels = np.full(sweep.n_points, -1, np.int64)
        point_labels[sweep.index] = labels
        return SweepClusters(boxes, probs, counts, point_labels)

    def _classify(self, sweep: ClusteredSweep, order: np.ndarray, clusters: Clusters, which: np.ndarray):
        """(len(which), K) probabilities of clusters ``which``, their points ``sweep.xyz[order]`` in runs."""
        clf = self.classifier
        feats = cluster_features(sweep.xyz, sweep.height, order, clusters, self.cfg.max_height_m)[which]
        points = (
            cluster_point_sets(sweep.xyz, sweep.height, order, clusters, which, clf.n_points)
            if clf.needs_points
            else None
        )
        return clf.predict_proba(feats, points)


@dataclass
class ClusteredSweep:
    """The clustered points of one sweep (those above the ground, below canopies, in range)."""

    n_points: int  # points of the whole input sweep
    index: np.ndarray  # (M,) their indices in the input
    xyz: np.ndarray  # (M, 3) m
    height: np.ndarray  # (M,) m above the ground surface
    clusters: Clusters
    order: np.ndarray  # kept points sorted by cluster (indices into xyz)

    def features(self, max_height_m: float) -> np.ndarray:
        return cluster_features(self.xyz, self.height, self.order, self.clusters, max_height_m)

    def point_sets(self, which: np.ndarray, n_points: int) -> np.ndarray:
        """(len(which), n_points, 3) points of clusters ``which`` in their box frame (cluster_point_sets)."""
        return cluster_point_sets(self.xyz, self.height, self.order, self.clusters, which, n_points)

    def point_labels(self) -> np.ndarray:
        """(n_points,) cluster of each input point, -1 = none."""
        labels = np.full(self.n_points, -1, np.int64)
        labels[self.index] = self.clusters.labels
        return labels


def cluster_sweep(xyz: np.ndarray, ground: Ground, cfg: DetectionConfig) -> ClusteredSweep:
    """Ground removal and clustering of points (N, 3) m in the sensor frame."""
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    r2 = xyz[:, 0] ** 2 + xyz[:, 1] ** 2
    near = np.flatnonzero(r2 <= cfg.ground_range_m**2)
    pts = xyz[near]
    seg = ground.segment(pts)
    h = seg.height
    keep = ~seg.ground & (h >= cfg.min_height_m) & (h <= cfg.max_height_m) & (r2[near] <= cfg.range_m**2)
    idx = np.flatnonzero(keep)
    clusters, order = cluster_points(pts[idx], h[idx], cfg.voxel_m, cfg.min_points)
    return ClusteredSweep(len(xyz), near[idx], pts[idx], h[idx], clusters, order)


def detections_of(found: SweepClusters, stamp_ns: int, min_score: float) -> list[Detection]:
    """Person / trolley detections of classified clusters with probability >= ``min_score``."""
    out = []
    for k, name in enumerate(CLASS_NAMES):
        if name not in _SEMANTIC or len(found) == 0:
            continue
        take = np.flatnonzero((np.argmax(found.probs, axis=1) == k) & (found.probs[:, k] >= min_score))
        out += [
            Detection(stamp_ns, _SEMANTIC[name], float(found.probs[i, k]), Box3D.from_row(found.boxes[i]))
            for i in take
        ]
    return out


def other_detections(
    stamp_ns: int, found: SweepClusters, moved: np.ndarray, min_points: int = 10
) -> list[Detection]:
    """Class "other" (:data:`OTHER_CLASS_ID`) detections of clusters that moved.

    ``moved`` (C,) bool is the caller's decision per cluster of ``found``: the cluster is not
    part of the static map (its voxels were free or unseen there before) and its points are
    where they were not in the previous sweeps. Clusters the classifier already calls person
    or trolley, and clusters under ``min_points`` points, are not repeated. The score is the
    classifier's clutter-complement 1 - p(clutter) floored at 0.5: a moving unknown thing is
    more likely an object than its shape alone says.
    """
    moved = np.asarray(moved, bool)
    if len(found) == 0:
        return []
    known = np.isin(np.argmax(found.probs, axis=1), [CLASS_NAMES.index(n) for n in _SEMANTIC])
    take = np.flatnonzero(moved & ~known & (found.counts >= min_points))
    score = np.maximum(1.0 - found.probs[:, -1], 0.5)
    boxes = [Box3D.from_row(found.boxes[i]) for i in take]
    return [Detection(stamp_ns, OTHER_CLASS_ID, float(score[i]), b) for i, b in zip(take, boxes, strict=True)]
