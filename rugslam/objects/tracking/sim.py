"""Track simulated detections in ``map``, as the paper's Table I does.

Both trackers get the same :class:`SimDetectionFrame` s and the ground-truth T_map_lidar of each
sweep (the pipeline passes its estimated poses instead), so they track in ``map``:
- rugslam: one :class:`FusionTracker` over every class (class-agnostic association, class by
  vote), lidar fused with the camera when the recording has one;
- AB3DMOT: one tracker per class, each fed that class's lidar boxes, as AB3DMOT runs.
Their scores against the ground truth: :mod:`rugslam.eval.tracking_sim`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rugslam.config import TrackingConfig
from rugslam.objects.detection.sim_detections import SimDetectionFrame
from rugslam.objects.detection.sim_truth import SimTruth
from rugslam.objects.tracking.ab3dmot import Ab3dmot, Ab3dmotSettings
from rugslam.objects.tracking.fusion import FusionTracker
from rugslam.types import FrameDetections, TrackReport, class_name

METHODS = ("rugslam", "ab3dmot")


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
