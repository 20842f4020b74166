"""CLEAR MOT (Bernardin & Stiefelhagen 2008) and identity (Ristani et al. 2016) metrics.

The input is a sequence of frames, each with the ground-truth ids, the hypothesis ids and a
distance matrix between them where NaN marks a pair that may not match (beyond the
threshold). The matching rules are those of py-motmetrics, the MOT Challenge reference:

- a correspondence from the previous frame is kept while its distance stays valid;
- the remaining objects and hypotheses are matched by the Hungarian algorithm (minimum total
  distance over the valid pairs);
- an identity switch is a ground-truth object matched to a hypothesis other than the one it was
  last matched to (at any earlier frame);
- a fragmentation is a transition from tracked to missed between an object's first and last
  tracked frame.

MOTA = 1 - (FN + FP + IDSW) / GT, MOTP = mean distance over matches (for IoU distances that is
1 - IoU, as py-motmetrics reports it). IDF1 = 2 IDTP / (GT + HYP) after the global one-to-one
assignment of ground-truth to hypothesis identities that maximises IDTP.

The paper's metrics (Huang et al.) are the same counts with a 3D Euclidean distance under
0.5 m: MOTA, MOTP in metres, and OCA, the share of matches whose hypothesis carries the
ground-truth class (:func:`paper_metrics`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from rugslam.errors import RugslamError
from rugslam.objects.tracking.association import min_cost_matching


class MotInputError(RugslamError):
    """A tracking result or ground-truth file is malformed."""


@dataclass
class FrameDistances:
    """One frame of an evaluation: ids and the pairwise distances (NaN = may not match)."""

    gt_ids: np.ndarray  # (G,) int64
    hyp_ids: np.ndarray  # (H,) int64
    dist: np.ndarray  # (G, H) float64
    gt_classes: np.ndarray | None = None  # (G,) int, for OCA
    hyp_classes: np.ndarray | None = None  # (H,) int, for OCA


@dataclass
class FrameMatches:
    """What the CLEAR matching decided in one frame: index pairs into the frame's arrays."""

    rows: np.ndarray  # (M,) indices into gt_ids
    cols: np.ndarray  # (M,) indices into hyp_ids
    switches: int


@dataclass
class ClearMot:
    """CLEAR MOT counts of one or more sequences (add them with +)."""

    num_gt: int = 0
    num_hyp: int = 0
    matches: int = 0
    fp: int = 0
    fn: int = 0
    idsw: int = 0
    frag: int = 0
    dist_sum: float = 0.0
    class_correct: int = 0  # matches whose classes agree (when classes are given)

    def __add__(self, other: ClearMot) -> ClearMot:
        return ClearMot(*(getattr(self, f) + getattr(other, f) for f in self.__dataclass_fields__))

    @property
    def mota(self) -> float:
        return 1.0 - (self.fn + self.fp + self.idsw) / self.num_gt if self.num_gt else float("nan")

    @property
    def motp(self) -> float:
        """Mean distance of the matches (1 - IoU for IoU distances, metres for 3D distances)."""
        return self.dist_sum / self.matches if self.matches else float("nan")

    @property
    def oca(self) -> float:
        """Object classification accuracy: share of matches with the right class."""
        return self.class_correct / self.matches if self.matches else float("nan")

    @property
    def recall(self) -> float:
        return self.matches / self.num_gt if self.num_gt else float("nan")

    @property
    def precision(self) -> float:
        return self.matches / self.num_hyp if self.num_hyp else float("nan")


@dataclass
class Identity:
    """Identity counts (IDTP, IDFP, IDFN) of one or more sequences."""

    idtp: int = 0
    num_gt: int = 0
    num_hyp: int = 0

    def __add__(self, other: Identity) -> Identity:
        return Identity(self.idtp + other.idtp, self.num_gt + other.num_gt, self.num_hyp + other.num_hyp)

    @property
    def idfp(self) -> int:
        return self.num_hyp - self.idtp

    @property
    def idfn(self) -> int:
        return self.num_gt - self.idtp

    @property
    def idf1(self) -> float:
        total = self.num_gt + self.num_hyp
        return 2.0 * self.idtp / total if total else float("nan")

    @property
    def idp(self) -> float:
        return self.idtp / self.num_hyp if self.num_hyp else float("nan")

    @property
    def idr(self) -> float:
        return self.idtp / self.num_gt if self.num_gt else float("nan")


# ---------------------------------------------------------------------------------------
# matching


@dataclass
class _ClearState:
    last_hyp: dict[int, int] = field(default_factory=dict)  # gt id -> last matched hyp id
    tracked: dict[int, list[bool]] = field(default_factory=dict)  # gt id -> matched per appearance


def _match_frame(frame: FrameDistances, state: _ClearState) -> FrameMatches:
    dist = np.array(frame.dist, dtype=np.float64, copy=True).reshape(len(frame.gt_ids), len(frame.hyp_ids))
    hyp_index = {int(h): j for j, h in enumerate(frame.hyp_ids)}
    rows: list[int] = []
    cols: list[int] = []
    switches = 0
    # 1. keep last correspondences that are still valid
    for i, g in enumerate(frame.gt_ids):
        j = hyp_index.get(state.last_hyp.get(int(g), -(2**62)))
        if j is not None and np.isfinite(dist[i, j]) and j not in cols:
            rows.append(i)
            cols.append(j)
    dist[rows, :] = np.nan
    dist[:, cols] = np.nan
    # 2. Hungarian on the rest
    new_rows, new_cols = min_cost_matching(dist)
    for i, j in zip(new_rows.tolist(), new_cols.tolist(), strict=True):
        g, h = int(frame.gt_ids[i]), int(frame.hyp_ids[j])
        if g in state.last_hyp and state.last_hyp[g] != h:
            switches += 1
        rows.append(i)
        cols.append(j)
    for i, j in zip(rows, cols, strict=True):
        state.last_hyp[int(frame.gt_ids[i])] = int(frame.hyp_ids[j])
    matched = set(rows)
    for i, g in enumerate(frame.gt_ids):
        state.tracked.setdefault(int(g), []).append(i in matched)
    return FrameMatches(np.asarray(rows, np.int64), np.asarray(cols, np.int64), switches)


def _fragmentations(tracked: Iterable[list[bool]]) -> int:
    """Tracked -> missed transitions between each object's first and last tracked frame."""
    total = 0
    for flags in tracked:
        f = np.asarray(flags, bool)
        if not f.any():
            continue
        idx = np.flatnonzero(f)
        span = f[idx[0] : idx[-1] + 1]
        total += int(np.count_nonzero(span[:-1] & ~span[1:]))
    return total


def clear_mot(frames: Iterable[FrameDistances]) -> ClearMot:
    """CLEAR MOT counts of one sequence (frames in time order)."""
    state = _ClearState()
    out = ClearMot()
    for frame in frames:
        m = _match_frame(frame, state)
        n_match = len(m.rows)
        out.num_gt += len(frame.gt_ids)
        out.num_hyp += len(frame.hyp_ids)
        out.matches += n_match
        out.fn += len(frame.gt_ids) - n_match
        out.fp += len(frame.hyp_ids) - n_match
        out.idsw += m.switches
        dist = np.asarray(frame.dist).reshape(len(frame.gt_ids), len(frame.hyp_ids))  # -1 fails on 0 rows
        out.dist_sum += float(dist[m.rows, m.cols].sum())
        if frame.gt_classes is not None and frame.hyp_classes is not None and n_match:
            gc = np.asarray(frame.gt_classes)[m.rows]
            hc = np.asarray(frame.hyp_classes)[m.cols]
            out.class_correct += int(np.count_nonzero(gc == hc))
    out.frag = _fragmentations(state.tracked.values())
    return out


def identity(frames: Sequence[FrameDistances]) -> Identity:
    """IDTP of the best one-to-one assignment of ground-truth to hypothesis identities."""
    gt_ids = np.unique(np.concatenate([f.gt_ids for f in frames] + [np.zeros(0, np.int64)]))
    hyp_ids = np.unique(np.concatenate([f.hyp_ids for f in frames] + [np.zeros(0, np.int64)]))
    out = Identity(num_gt=sum(len(f.gt_ids) for f in frames), num_hyp=sum(len(f.hyp_ids) for f in frames))
    if len(gt_ids) == 0 or len(hyp_ids) == 0:
        return out
    # co-occurrence: frames in which a ground-truth and a hypothesis identity could match
    overlap = np.zeros((len(gt_ids), len(hyp_ids)), np.int64)
    for f in frames:
        if len(f.gt_ids) and len(f.hyp_ids):
            ok = np.isfinite(np.asarray(f.dist).reshape(len(f.gt_ids), len(f.hyp_ids)))
            r, c = np.nonzero(ok)
            np.add.at(
                overlap, (np.searchsorted(gt_ids, f.gt_ids[r]), np.searchsorted(hyp_ids, f.hyp_ids[c])), 1
            )
    rows, cols = linear_sum_assignment(-overlap)
    out.idtp = int(overlap[rows, cols].sum())
    return out


# ---------------------------------------------------------------------------------------
# distances


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of axis-aligned boxes (N, 4) x (M, 4) given as left, top, right, bottom."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    w = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    h = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(w, 0, None) * np.clip(h, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def box_ioa(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over the area of ``a`` (N, 4) for each box of ``b`` (M, 4): left, top, right, bottom."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    w = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    h = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(w, 0, None) * np.clip(h, 0, None)
    area_a = ((a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]))[:, None]
    return np.divide(inter, area_a, out=np.zeros_like(inter), where=area_a > 0)


def iou_distance(iou: np.ndarray, min_iou: float) -> np.ndarray:
    """1 - IoU, NaN where IoU < ``min_iou`` (the pair may not match)."""
    dist = 1.0 - np.asarray(iou, np.float64)
    dist[dist > 1.0 - min_iou] = np.nan
    return dist


def euclidean_distance(gt_xyz: np.ndarray, hyp_xyz: np.ndarray, max_dist_m: float) -> np.ndarray:
    """Pairwise Euclidean distance (m), NaN beyond ``max_dist_m``."""
    d = np.linalg.norm(np.asarray(gt_xyz)[:, None, :] - np.asarray(hyp_xyz)[None, :, :], axis=-1)
    d[d > max_dist_m] = np.nan
    return d


# ---------------------------------------------------------------------------------------
# MOT Challenge files


@dataclass
class MotBoxes:
    """Boxes of one MOT Challenge file: one row per box."""

    frames: np.ndarray  # (N,) int64
    ids: np.ndarray  # (N,) int64
    ltrb: np.ndarray  # (N, 4) left, top, right, bottom, pixels
    conf: np.ndarray  # (N,)

    def frame(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        sel = self.frames == k
        return self.ids[sel], self.ltrb[sel]


def read_mot_challenge(path: str | Path) -> MotBoxes:
    """Read a MOT Challenge text file: frame, id, left, top, width, height, conf, ..."""
    path = Path(path)
    if not path.is_file():
        raise MotInputError(f"MOT file not found: {path}")
    try:
        data = np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError as exc:
        raise MotInputError(f"{path}: not a MOT Challenge file ({exc})") from exc
    if data.size == 0:
        data = np.zeros((0, 7))
    if data.shape[1] < 7:
        raise MotInputError(f"{path}: expected at least 7 comma-separated columns, found {data.shape[1]}")
    ltrb = np.column_stack([data[:, 2], data[:, 3], data[:, 2] + data[:, 4], data[:, 3] + data[:, 5]])
    return MotBoxes(data[:, 0].astype(np.int64), data[:, 1].astype(np.int64), ltrb, data[:, 6])


def box_frames(gt: MotBoxes, hyp: MotBoxes) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per frame (every frame in either file, in order): gt ids, hyp ids, IoU matrix."""
    out = []
    for k in np.union1d(gt.frames, hyp.frames):
        g_ids, g_box = gt.frame(int(k))
        h_ids, h_box = hyp.frame(int(k))
        out.append((g_ids, h_ids, box_iou(g_box, h_box)))
    return out


def paper_metrics(frames: Iterable[FrameDistances]) -> ClearMot:
    """The paper's MOTA / MOTP (m) / OCA: CLEAR counts over 3D distance frames with classes.

    Build the frames with :func:`euclidean_distance` at 0.5 m and pass the classes; read
    ``.mota``, ``.motp`` (metres) and ``.oca`` from the result.
    """
    return clear_mot(frames)
