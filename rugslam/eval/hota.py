"""HOTA: Higher Order Tracking Accuracy (Luiten et al., IJCV 2021), as TrackEval defines it.

For each localisation threshold alpha in 0.05, 0.10, ..., 0.95:
- detections are matched per frame by the Hungarian algorithm on similarity weighted by a
  global alignment score (how well each gt/hyp identity pair overlaps over the whole
  sequence), keeping only matches with similarity >= alpha;
- DetA = TP / (TP + FN + FP); AssA = mean over TPs of |TPA| / (|TPA| + |FNA| + |FPA|);
- HOTA_alpha = sqrt(DetA * AssA).
HOTA is the mean of HOTA_alpha over the 19 thresholds. Sequences combine by summing TP/FN/FP
and TP-weighting AssA and LocA.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

ALPHAS = np.arange(0.05, 0.99, 0.05)
_EPS = np.finfo(float).eps


@dataclass
class SimilarityFrame:
    """One frame: ground-truth and hypothesis ids and their similarity (IoU, 0..1)."""

    gt_ids: np.ndarray  # (G,) int64
    hyp_ids: np.ndarray  # (H,) int64
    similarity: np.ndarray  # (G, H)


@dataclass
class Hota:
    """Per-alpha HOTA counts of one or more sequences (combine with :func:`combine`)."""

    tp: np.ndarray  # (19,)
    fn: np.ndarray
    fp: np.ndarray
    ass_a: np.ndarray
    ass_re: np.ndarray
    ass_pr: np.ndarray
    loc_a: np.ndarray

    @property
    def det_a(self) -> np.ndarray:
        return self.tp / np.maximum(1.0, self.tp + self.fn + self.fp)

    @property
    def det_re(self) -> np.ndarray:
        return self.tp / np.maximum(1.0, self.tp + self.fn)

    @property
    def det_pr(self) -> np.ndarray:
        return self.tp / np.maximum(1.0, self.tp + self.fp)

    @property
    def hota_alpha(self) -> np.ndarray:
        return np.sqrt(self.det_a * self.ass_a)

    @property
    def hota(self) -> float:
        return float(self.hota_alpha.mean())

    @property
    def deta(self) -> float:
        return float(self.det_a.mean())

    @property
    def assa(self) -> float:
        return float(self.ass_a.mean())

    @property
    def loca(self) -> float:
        return float(self.loc_a.mean())


def _relabel(frames: Sequence[SimilarityFrame]) -> tuple[list[np.ndarray], list[np.ndarray], int, int]:
    gt_all = np.unique(np.concatenate([f.gt_ids for f in frames] + [np.zeros(0, np.int64)]))
    hyp_all = np.unique(np.concatenate([f.hyp_ids for f in frames] + [np.zeros(0, np.int64)]))
    gt = [np.searchsorted(gt_all, f.gt_ids) for f in frames]
    hyp = [np.searchsorted(hyp_all, f.hyp_ids) for f in frames]
    return gt, hyp, len(gt_all), len(hyp_all)


def hota(frames: Sequence[SimilarityFrame]) -> Hota:
    """HOTA counts of one sequence."""
    n_a = len(ALPHAS)
    tp, fn, fp, loc = (np.zeros(n_a) for _ in range(4))
    gt_idx, hyp_idx, n_gt, n_hyp = _relabel(frames)
    sims = [
        np.asarray(f.similarity, np.float64).reshape(len(g), len(h))
        for f, g, h in zip(frames, gt_idx, hyp_idx, strict=True)
    ]

    # global alignment between identities, from soft per-frame overlaps
    potential = np.zeros((n_gt, n_hyp))
    gt_count = np.zeros((n_gt, 1))
    hyp_count = np.zeros((1, n_hyp))
    for g, h, s in zip(gt_idx, hyp_idx, sims, strict=True):
        denom = s.sum(0)[None, :] + s.sum(1)[:, None] - s
        soft = np.divide(s, denom, out=np.zeros_like(s), where=denom > _EPS)
        potential[g[:, None], h[None, :]] += soft
        gt_count[g] += 1
        hyp_count[0, h] += 1
    alignment = potential / np.maximum(_EPS, gt_count + hyp_count - potential)

    matches = np.zeros((n_a, n_gt, n_hyp))
    for g, h, s in zip(gt_idx, hyp_idx, sims, strict=True):
        if len(g) == 0 or len(h) == 0:
            fn += len(g)
            fp += len(h)
            continue
        rows, cols = linear_sum_assignment(-(alignment[g[:, None], h[None, :]] * s))
        matched_sim = s[rows, cols]
        for a, alpha in enumerate(ALPHAS):
            ok = matched_sim >= alpha - _EPS
            n = int(ok.sum())
            tp[a] += n
            fn[a] += len(g) - n
            fp[a] += len(h) - n
            if n:
                loc[a] += matched_sim[ok].sum()
                matches[a, g[rows[ok]], h[cols[ok]]] += 1

    ass_a, ass_re, ass_pr = (np.zeros(n_a) for _ in range(3))
    for a in range(n_a):
        m = matches[a]
        ass_a[a] = (m * m / np.maximum(1.0, gt_count + hyp_count - m)).sum() / max(1.0, tp[a])
        ass_re[a] = (m * m / np.maximum(1.0, gt_count)).sum() / max(1.0, tp[a])
        ass_pr[a] = (m * m / np.maximum(1.0, hyp_count)).sum() / max(1.0, tp[a])
    loc_a = np.maximum(1e-10, loc) / np.maximum(1e-10, tp)
    return Hota(tp, fn, fp, ass_a, ass_re, ass_pr, loc_a)


def combine(results: Sequence[Hota]) -> Hota:
    """Several sequences as one: counts summed, AssA/AssRe/AssPr/LocA weighted by TP."""
    tp = sum(r.tp for r in results)
    fn = sum(r.fn for r in results)
    fp = sum(r.fp for r in results)

    def weighted(name: str) -> np.ndarray:
        return sum(getattr(r, name) * r.tp for r in results) / np.maximum(1.0, tp)

    loc_a = np.maximum(1e-10, sum(r.loc_a * r.tp for r in results)) / np.maximum(1e-10, tp)
    return Hota(tp, fn, fp, weighted("ass_a"), weighted("ass_re"), weighted("ass_pr"), loc_a)


@dataclass
class Clear:
    """CLEAR MOT counts as TrackEval computes them on similarity frames (Bernardin & Stiefelhagen 2008).

    Per frame, ground truth and hypotheses are matched one to one by the Hungarian algorithm
    on similarity, only pairs with similarity >= the threshold (0.5 IoU) may match, and a pair
    that was matched in the previous frame is preferred over any other (a bonus larger than
    any similarity). An identity switch is a ground-truth object matched to another id than
    the one it was last matched to, at any earlier frame; a fragmentation is each resumption
    of tracking after the first. MOTA = (TP - FP - IDSW) / (TP + FN).
    """

    tp: int = 0
    fn: int = 0
    fp: int = 0
    idsw: int = 0
    frag: int = 0
    similarity_sum: float = 0.0  # over matches, for MOTP

    def __add__(self, other: Clear) -> Clear:
        return Clear(*(getattr(self, k) + getattr(other, k) for k in vars(self)))

    @property
    def n_gt(self) -> int:
        return self.tp + self.fn

    @property
    def mota(self) -> float:
        return (self.tp - self.fp - self.idsw) / max(1, self.n_gt)

    @property
    def motp(self) -> float:
        return self.similarity_sum / max(1, self.tp)

    @property
    def recall(self) -> float:
        return self.tp / max(1, self.n_gt)

    @property
    def precision(self) -> float:
        return self.tp / max(1, self.tp + self.fp)


def clear(
    frames: Sequence[SimilarityFrame],
    threshold: float = 0.5,
    on_match: Callable[[int, int, int], None] | None = None,
) -> Clear:
    """CLEAR MOT counts of one sequence (TrackEval's rules, see :class:`Clear`).

    ``on_match(frame index, gt id, hypothesis id)``, if given, sees every match (for analyses).
    """
    out = Clear()
    last: dict[int, int] = {}  # gt id -> hypothesis id it was last matched to
    previous: dict[int, int] = {}  # gt id -> hypothesis id matched in the previous frame
    starts: dict[int, int] = {}  # gt id -> how often its tracking (re)started
    for k, f in enumerate(frames):
        g, h = np.asarray(f.gt_ids), np.asarray(f.hyp_ids)
        s = np.asarray(f.similarity, np.float64).reshape(len(g), len(h))
        if len(g) == 0 or len(h) == 0:
            out.fp += len(h)
            out.fn += len(g)
            continue  # TrackEval keeps the previous frame's matches across an empty frame
        kept = np.array([previous.get(int(gi), -1) for gi in g])[:, None] == h[None, :]
        score = np.where(s >= threshold - _EPS, 1000.0 * kept + s, 0.0)
        rows, cols = linear_sum_assignment(-score)
        ok = score[rows, cols] > _EPS
        rows, cols = rows[ok], cols[ok]
        now: dict[int, int] = {}
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            gi, hi = int(g[r]), int(h[c])
            if on_match is not None:
                on_match(k, gi, hi)
            if gi in last and last[gi] != hi:
                out.idsw += 1
            if gi not in previous:
                starts[gi] = starts.get(gi, 0) + 1
            last[gi] = now[gi] = hi
        previous = now
        out.tp += len(rows)
        out.fn += len(g) - len(rows)
        out.fp += len(h) - len(rows)
        out.similarity_sum += float(s[rows, cols].sum())
    out.frag = sum(max(0, n - 1) for n in starts.values())
    return out
