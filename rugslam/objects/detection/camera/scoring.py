"""Image detections against true 2D boxes: matching at an IoU and average precision per class.

Per image and class, detections are matched greedily by descending score, each to the still
unmatched true box of highest IoU at or above the threshold (PASCAL VOC's rule). A true box is
"must find" or "don't care" (for example too small to count): a detection matched to a
don't-care box is neither a true nor a false positive. AP is
:func:`rugslam.eval.detection.average_precision` (all-point interpolation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rugslam.eval.detection import average_precision


def iou_2d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(A, B) intersection over union of boxes (A, 4) and (B, 4): u_min, v_min, u_max, v_max px."""
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=-1)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


@dataclass
class ImageScore:
    """One class over many images, at one IoU threshold."""

    iou: float = 0.5
    scores: list[np.ndarray] = field(default_factory=list)
    tp: list[np.ndarray] = field(default_factory=list)
    positives: int = 0
    images: int = 0

    def add(self, det: np.ndarray, scores: np.ndarray, gt: np.ndarray, must_find: np.ndarray) -> None:
        """Score one image's detections (D, 4) with scores (D,) against its true boxes (G, 4)."""
        det, gt = np.asarray(det, float).reshape(-1, 4), np.asarray(gt, float).reshape(-1, 4)
        scores, must_find = np.asarray(scores, float).reshape(-1), np.asarray(must_find, bool).reshape(-1)
        tp = np.zeros(len(det), bool)
        ignored = np.zeros(len(det), bool)
        if len(det) and len(gt):
            overlap = iou_2d(det, gt)
            taken = np.zeros(len(gt), bool)
            for i in np.argsort(-scores, kind="stable"):
                cand = np.flatnonzero(~taken & (overlap[i] >= self.iou))
                if len(cand):
                    j = cand[np.argmax(overlap[i, cand])]
                    taken[j] = True
                    tp[i], ignored[i] = bool(must_find[j]), not must_find[j]
        self.scores.append(scores[~ignored])
        self.tp.append(tp[~ignored])
        self.positives += int(must_find.sum())
        self.images += 1

    def _flat(self) -> tuple[np.ndarray, np.ndarray]:
        s = np.concatenate(self.scores) if self.scores else np.zeros(0)
        t = np.concatenate(self.tp) if self.tp else np.zeros(0, bool)
        return s, t

    def ap(self) -> float:
        return average_precision(*self._flat(), self.positives)

    def recall(self, min_score: float) -> float:
        """Share of must-find boxes matched by a detection scoring at least ``min_score``."""
        s, t = self._flat()
        return float(np.sum(t & (s >= min_score)) / self.positives) if self.positives else float("nan")

    def false_positives_per_image(self, min_score: float) -> float:
        s, t = self._flat()
        return float(np.sum(~t & (s >= min_score)) / max(self.images, 1))
