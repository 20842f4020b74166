"""Score tracks against the simulator's ground truth, as the paper's Table I does.

The ground truth of a sweep is the actors that at least ``min_lidar_points`` lidar points hit
(an actor no point hits cannot be detected by lidar, so it counts against no one).
Scores: the paper's MOTA / MOTP (m) / OCA at 0.5 m centre distance; CLEAR MOT and IDF1 at 3D
IoU 0.25; HOTA on 3D IoU.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rugslam.eval import hota as ht
from rugslam.eval import mot
from rugslam.objects.detection.sim_truth import SimTruth
from rugslam.objects.tracking import boxes as bx
from rugslam.types import TrackReport

PAPER_DIST_M = 0.5  # the paper: a track recalls an object within 0.5 m
CLEAR_IOU_3D = 0.25  # as AB3DMOT evaluates KITTI in 3D


@dataclass
class SimScores:
    """Tracking scores of one or more recordings (add them with +)."""

    paper: mot.ClearMot  # 0.5 m distance: .mota, .motp (m), .oca
    clear: mot.ClearMot  # 3D IoU 0.25: .mota, .motp (1 - IoU), fp, fn, idsw, frag
    identity: mot.Identity  # 3D IoU 0.25: .idf1
    hota: ht.Hota  # on 3D IoU

    def __add__(self, other: SimScores) -> SimScores:
        return SimScores(
            self.paper + other.paper,
            self.clear + other.clear,
            self.identity + other.identity,
            ht.combine([self.hota, other.hota]),
        )


def ground_truth_frames(
    truth: SimTruth, min_lidar_points: int = 1
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per sweep: (ids, classes, boxes in map) of the actors counted as ground truth."""
    o = truth.objects
    out = []
    for k in range(len(truth)):
        sel = (o.frame == k) & (o.lidar_points >= min_lidar_points)
        out.append((o.ids[sel], o.classes[sel], o.boxes[sel]))
    return out


def score(truth: SimTruth, reports: Sequence[TrackReport], min_lidar_points: int = 1) -> SimScores:
    """The paper's metrics, CLEAR MOT, IDF1 and HOTA of one recording's tracks."""
    paper, clear, sim = [], [], []
    for (gid, gcls, gbox), rep in zip(ground_truth_frames(truth, min_lidar_points), reports, strict=True):
        shape = (len(gid), len(rep.ids))
        dist = mot.euclidean_distance(gbox[:, :3], rep.boxes[:, :3], PAPER_DIST_M).reshape(shape)
        iou = bx.iou_3d(gbox, rep.boxes).reshape(shape)
        paper.append(mot.FrameDistances(gid, rep.ids, dist, gcls, rep.classes))
        clear.append(mot.FrameDistances(gid, rep.ids, mot.iou_distance(iou, CLEAR_IOU_3D), gcls, rep.classes))
        sim.append(ht.SimilarityFrame(gid, rep.ids, iou))
    return SimScores(mot.paper_metrics(paper), mot.clear_mot(clear), mot.identity(clear), ht.hota(sim))
