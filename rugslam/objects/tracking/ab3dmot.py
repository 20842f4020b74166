"""AB3DMOT baseline, written from its paper (Weng, Wang, Held, Kitani, IROS 2020).

- State: a 10-D constant-velocity Kalman filter over the 7-DoF box (x, y, z, yaw, l, w, h)
  plus the centre's velocity (vx, vy, vz), one step per frame.
- Association: 3D IoU or 3D GIoU between predicted and detected boxes, Hungarian matching,
  a match only at affinity >= the class's threshold.
- Orientation correction: a measured heading more than 90 degrees from the predicted one is
  turned by 180 degrees first (a detector cannot tell front from back reliably).
- Birth and death: every unmatched detection starts a track; a track is reported once it has
  ``min_hits`` consecutive matches (or during the first ``min_hits`` frames) and only in frames
  where it was matched; ``max_age`` frames without a match delete it.
- Per-class settings: the ones AB3DMOT publishes for KITTI with PointRCNN detections (GIoU;
  car threshold -0.2, min_hits 3, max_age 2; pedestrian -0.4, 1, 4), in ``TrackingConfig.classes``.
  For other data sets (the simulator) one tracker runs per detected class, as AB3DMOT does.
The filter noises are AB3DMOT's: initial variance 10 on the box and 10^4 on the velocity,
process variance 1 on the box and 0.01 on the velocity, measurement variance 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.config import TrackingConfig
from rugslam.geometry import transform_boxes, wrap_angle
from rugslam.objects.tracking import boxes as bx
from rugslam.objects.tracking.association import gated_assignment
from rugslam.objects.tracking.kalman import KalmanBank
from rugslam.objects.tracking.lifecycle import Lifecycle
from rugslam.objects.tracking.projection import Projector, projected_box2d, world_projector
from rugslam.types import FrameDetections, TrackReport


@dataclass
class Ab3dmotSettings:
    metric: str  # "giou_3d" or "iou_3d"
    threshold: float  # minimum affinity of a match
    min_hits: int
    max_age: int

    @staticmethod
    def for_class(cfg: TrackingConfig, class_name: str) -> Ab3dmotSettings:
        """The class's entry of ``cfg.classes`` (KITTI car and pedestrian: AB3DMOT's published values)."""
        c = cfg.for_class(class_name)
        return Ab3dmotSettings(cfg.ab3dmot_metric, c.ab3dmot_threshold, c.ab3dmot_min_hits, c.ab3dmot_max_age)


class Ab3dmot:
    """AB3DMOT over one class; same input and output as :class:`FusionTracker` (image unused)."""

    def __init__(
        self, settings: Ab3dmotSettings, project: Projector | None = None, image_size=(1242, 375)
    ) -> None:
        self.s, self.project, self.image_size = settings, project, image_size
        self.kf = KalmanBank(7, 3, p0=[10.0] * 7 + [1e4] * 3, q=[1.0] * 7 + [0.01] * 3, r=[1.0] * 7)
        self.life = Lifecycle(settings.min_hits, settings.max_age)
        self.frame_index = 0
        self.affinity = bx.giou_3d if settings.metric == "giou_3d" else bx.iou_3d

    def step(self, det: FrameDetections, T_world_sensor: np.ndarray | None = None) -> TrackReport:
        """One frame; with ``T_world_sensor`` the boxes are tracked in the world frame."""
        self.kf.predict(1.0)
        self.kf.x[:, bx.YAW] = wrap_angle(self.kf.x[:, bx.YAW])
        pred = self.kf.x[:, :7]
        boxes = np.asarray(det.boxes, float).reshape(-1, 7)
        if T_world_sensor is not None:
            boxes = transform_boxes(boxes, T_world_sensor)
        aff = self.affinity(pred, boxes)
        rows, cols = gated_assignment(-aff, -self.s.threshold)

        z = boxes[cols].copy()
        # orientation correction: flip the state's heading when the measurement points backwards
        diff = wrap_angle(z[:, bx.YAW] - self.kf.x[rows, bx.YAW])
        flip = np.abs(diff) > np.pi / 2
        self.kf.x[rows[flip], bx.YAW] = wrap_angle(self.kf.x[rows[flip], bx.YAW] + np.pi)
        z[:, bx.YAW] = self.kf.x[rows, bx.YAW] + wrap_angle(z[:, bx.YAW] - self.kf.x[rows, bx.YAW])
        self.kf.update(rows, z)
        self.kf.x[:, bx.YAW] = wrap_angle(self.kf.x[:, bx.YAW])

        measured = np.zeros(len(pred), bool)
        measured[rows] = True
        self.life.vote(rows, det.classes[cols], det.scores[cols])
        self.life.record(measured, measured)
        alive = self.life.alive()
        self.kf.keep(alive)
        self.life.keep(alive)
        measured = measured[alive]

        new = np.setdiff1d(np.arange(len(boxes)), cols)
        self.kf.add(boxes[new])
        self.life.add(det.classes[new], det.scores[new])
        measured = np.concatenate([measured, np.ones(len(new), bool)])

        show = self.life.reportable(measured, self.frame_index)
        self.frame_index += 1
        out = self.kf.x[show, :7]
        b2 = np.full((len(out), 4), np.nan)
        project = world_projector(self.project, T_world_sensor)
        if project is not None:
            b2 = projected_box2d(out, project, *self.image_size)
        return TrackReport(
            det.stamp_ns, self.life.ids[show], out, self.kf.velocity[show], self.life.score[show],
            self.life.classes()[show] if len(self.life) else np.zeros(0, np.int64), b2,
        )  # fmt: skip
