"""Track simulated detections in ``map`` and score the tracks against the simulator's ground truth.

Both trackers get the same :class:`SimDetectionFrame` s and the ground-truth T_map_lidar of each
sweep (the pipeline passes its estimated poses instead), so they track in ``map``:
- rugslam: one :class:`FusionTracker` over every class (class-agnostic association, class by
  vote), lidar fused with the camera when the recording has one;
- AB3DMOT: one tracker per class, each fed that class's lidar boxes, as AB3DMOT runs.
The ground truth of a sweep is the actors that at least ``min_lidar_points`` lidar points hit
(an actor no point hits cannot be detected by lidar, so it counts against no one).
Scores: the paper's MOTA / MOTP (m) / OCA at 0.5 m centre distance; CLEAR MOT and IDF1 at 3D
IoU 0.25; HOTA on 3D IoU.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rugslam.config import TrackingConfig
from rugslam.eval import hota as ht
from rugslam.eval import mot
from rugslam.objects.detection.sim_detections import SimDetectionFrame
from rugslam.objects.detection.sim_truth import SimTruth
from rugslam.objects.tracking import boxes as bx
from rugslam.objects.tracking.ab3dmot import Ab3dmot, Ab3dmotSettings
from rugslam.objects.tracking.frames import FrameDetections, TrackReport
from rugslam.objects.tracking.fusion import FusionTracker
from rugslam.types import class_name

METHODS = ("rugslam", "ab3dmot")
PAPER_DIST_M = 0.5  # the paper: a track recalls an object within 0.5 m
CLEAR_IOU_3D = 0.25  # as AB3DMOT evaluates KITTI in 3D


def track_fusion(
    cfg: TrackingConfig, truth: SimTruth, frames: Sequence[SimDetectionFrame]
) -> list[TrackReport]:
    """rugslam's fusion tracker over every class, in ``map``."""
    cam = truth.camera
    if cam is not None:
        cfg = cfg.model_copy(update={"image_width_px": cam.width, "image_height_px": cam.height})
    tracker = FusionTracker(cfg, cam.projector() if cam is not None else None)
    return [tracker.step(f.frame_detections(), f.T_map_lidar) for f in frames]


def _select(fd: FrameDetections, mask: np.ndarray) -> FrameDetections:
    return FrameDetections(fd.stamp_ns, fd.boxes[mask], fd.scores[mask], fd.classes[mask])


def track_ab3dmot(
    cfg: TrackingConfig, frames: Sequence[SimDetectionFrame], classes: Sequence[int]
) -> list[TrackReport]:
    """AB3DMOT, one tracker per class with that class's settings, in ``map``; ids unique across classes."""
    per_class = []
    for k, c in enumerate(classes):
        tracker = Ab3dmot(Ab3dmotSettings.for_class(cfg, class_name(c)))
        reps = []
        for f in frames:
            fd = f.frame_detections()
            rep = tracker.step(_select(fd, fd.classes == c), f.T_map_lidar)
            rep.ids = rep.ids + k * 1_000_000  # one id space for all classes
            reps.append(rep)
        per_class.append(reps)
    return [_merge([reps[i] for reps in per_class]) for i in range(len(frames))]


def _merge(reports: Sequence[TrackReport]) -> TrackReport:
    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(r, name) for r in reports])

    return TrackReport(
        reports[0].stamp_ns,
        cat("ids"),
        cat("boxes"),
        cat("velocities"),
        cat("scores"),
        cat("classes"),
        cat("box2d"),
    )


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
