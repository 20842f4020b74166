"""3D object detection scores: matching per frame, average precision and recall over a sequence.

A detection matches a true object of its class when their bird's-eye-view centres are within
a distance (m) or their 3D IoU reaches a threshold (rugslam.objects.tracking.boxes.iou_3d).
Per frame, detections are matched greedily by descending score, each to the best still
unmatched object it may match. True objects are either "must find" (they count for recall)
or "don't care" (too few points, too far): a detection on a don't-care object is neither a
true nor a false positive. AP is the area under the precision-recall curve with precision
made monotone (all-point interpolation, as PASCAL VOC since 2010).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rugslam.objects.tracking.boxes import iou_3d


def affinity(det: np.ndarray, gt: np.ndarray, criterion: str) -> tuple[np.ndarray, np.ndarray]:
    """(D, G) affinity (higher is better) and whether each pair may match.

    ``criterion`` is ``"bev:<m>"`` (centre distance at most <m> metres) or ``"iou:<t>"`` (3D IoU
    at least <t>). Boxes are (N, 7) rows x, y, z, yaw, l, w, h.
    """
    kind, _, value = criterion.partition(":")
    thr = float(value)
    if kind == "bev":
        d = np.linalg.norm(det[:, None, :2] - gt[None, :, :2], axis=-1)
        return -d, d <= thr
    if kind == "iou":
        iou = iou_3d(det, gt)
        return iou, iou >= thr
    raise ValueError(f"unknown criterion {criterion!r} (bev:<m> or iou:<t>)")


def match_frame(
    det: np.ndarray, scores: np.ndarray, gt: np.ndarray, must_find: np.ndarray, criterion: str
) -> tuple[np.ndarray, np.ndarray]:
    """Per detection: true positive (D,) bool and ignored (on a don't-care object) (D,) bool."""
    tp = np.zeros(len(det), bool)
    ignored = np.zeros(len(det), bool)
    if len(det) == 0 or len(gt) == 0:
        return tp, ignored
    aff, ok = affinity(det, gt, criterion)
    taken = np.zeros(len(gt), bool)
    for i in np.argsort(-scores, kind="stable"):
        # a must-find object first, then a don't-care one, each the best affinity of its kind
        for want in (True, False):
            cand = np.flatnonzero(ok[i] & ~taken & (must_find == want))
            if len(cand):
                j = cand[np.argmax(aff[i, cand])]
                taken[j] = True
                tp[i], ignored[i] = want, not want
                break
    return tp, ignored


def average_precision(scores: np.ndarray, tp: np.ndarray, n_positives: int) -> float:
    """All-point interpolated AP of scored detections (ignored ones removed beforehand)."""
    if n_positives == 0:
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    hits = tp[order].astype(float)
    cum_tp = np.cumsum(hits)
    precision = cum_tp / np.arange(1, len(hits) + 1)
    recall = cum_tp / n_positives
    # monotone precision envelope, then the area under the recall steps
    precision = np.maximum.accumulate(precision[::-1])[::-1] if len(precision) else precision
    recall_steps = np.diff(np.concatenate([[0.0], recall]))
    return float(np.sum(precision * recall_steps))


@dataclass
class DetectionScore:
    """Accumulates one class over frames for one matching criterion."""

    criterion: str
    scores: list[np.ndarray] = field(default_factory=list)
    tp: list[np.ndarray] = field(default_factory=list)
    positives: int = 0

    def add(self, det: np.ndarray, scores: np.ndarray, gt: np.ndarray, must_find: np.ndarray) -> np.ndarray:
        """Score one frame; returns the per-detection true-positive mask (ignored ones False)."""
        det, gt = np.asarray(det, float).reshape(-1, 7), np.asarray(gt, float).reshape(-1, 7)
        scores, must_find = np.asarray(scores, float), np.asarray(must_find, bool)
        tp, ignored = match_frame(det, scores, gt, must_find, self.criterion)
        self.scores.append(scores[~ignored])
        self.tp.append(tp[~ignored])
        self.positives += int(must_find.sum())
        return tp

    def ap(self) -> float:
        s = np.concatenate(self.scores) if self.scores else np.zeros(0)
        t = np.concatenate(self.tp) if self.tp else np.zeros(0, bool)
        return average_precision(s, t, self.positives)

    def recall(self, min_score: float) -> float:
        """Share of must-find objects matched by a detection with score >= ``min_score``."""
        if self.positives == 0:
            return float("nan")
        s = np.concatenate(self.scores) if self.scores else np.zeros(0)
        t = np.concatenate(self.tp) if self.tp else np.zeros(0, bool)
        return float(np.sum(t & (s >= min_score)) / self.positives)
