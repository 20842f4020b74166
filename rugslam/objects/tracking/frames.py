"""What a tracker consumes and reports per frame, as arrays (one row per object)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from rugslam.objects.tracking import boxes as bx
from rugslam.types import Box3D, Detection, TrackedObject

#: Projects (N, 3) points of the tracking frame to pixels (N, 2), with an in-front mask (N,).
Projector = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class FrameDetections:
    """One frame's detections: lidar boxes and image boxes (image boxes may be absent).

    ``image_boxes`` None means the frame has no image (lidar-only frame); an empty (0, 4)
    array means an image in which nothing was detected.
    """

    stamp_ns: int
    boxes: np.ndarray  # (N, 7) x, y, z, yaw, l, w, h in the sensor frame (m, rad)
    scores: np.ndarray  # (N,)
    classes: np.ndarray  # (N,) int class ids
    image_boxes: np.ndarray | None = None  # (K, 4) u_min, v_min, u_max, v_max, px
    image_scores: np.ndarray | None = None  # (K,)

    @staticmethod
    def from_detections(
        stamp_ns: int, lidar: Sequence[Detection], image: Sequence[Detection] | None
    ) -> FrameDetections:
        """From Detection records (e.g. a simulated detector's): 3D ones from lidar, 2D from the image."""
        with_box = [d for d in lidar if d.box is not None]
        frame = FrameDetections(
            stamp_ns,
            bx.to_array([d.box for d in with_box]),
            np.array([d.score for d in with_box], float),
            np.array([d.class_id for d in with_box], np.int64),
        )
        if image is not None:
            with_2d = [d for d in image if d.box2d is not None]
            frame.image_boxes = np.array([d.box2d for d in with_2d], float).reshape(-1, 4)
            frame.image_scores = np.array([d.score for d in with_2d], float)
        return frame


@dataclass
class TrackReport:
    """Tracks reported in one frame."""

    stamp_ns: int
    ids: np.ndarray  # (M,) int64
    boxes: np.ndarray  # (M, 7) in the tracking frame
    velocities: np.ndarray  # (M, 3) m/s
    scores: np.ndarray  # (M,)
    classes: np.ndarray  # (M,)
    box2d: np.ndarray  # (M, 4) px, NaN where no image box

    def records(self) -> list[TrackedObject]:
        out = []
        for i in range(len(self.ids)):
            box2d = None if np.isnan(self.box2d[i]).any() else self.box2d[i].copy()
            b = self.boxes[i]
            box = Box3D(center=b[:3].copy(), size=b[4:7].copy(), yaw=float(b[3]))
            out.append(
                TrackedObject(
                    self.stamp_ns, int(self.ids[i]), int(self.classes[i]), float(self.scores[i]), box,
                    self.velocities[i].copy(), box2d,
                )
            )  # fmt: skip
        return out


def transform_boxes(boxes: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Boxes moved by a 4x4 pose (its yaw added; upright boxes assume T keeps z up)."""
    out = np.array(boxes, float, copy=True).reshape(-1, 7)
    out[:, :3] = out[:, :3] @ T[:3, :3].T + T[:3, 3]
    out[:, bx.YAW] += np.arctan2(T[1, 0], T[0, 0])
    return out


def world_projector(project: Projector | None, T_world_sensor: np.ndarray | None) -> Projector | None:
    """A sensor-frame projector made to take world-frame points (unchanged without a pose)."""
    if project is None or T_world_sensor is None:
        return project
    T_sensor_world = np.linalg.inv(T_world_sensor)

    def from_world(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return project(np.asarray(xyz, float) @ T_sensor_world[:3, :3].T + T_sensor_world[:3, 3])

    return from_world


def box_centres_2d(box2d: np.ndarray) -> np.ndarray:
    b = np.asarray(box2d, float).reshape(-1, 4)
    return np.column_stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2])


def projected_box2d(boxes: np.ndarray, project: Projector, width: int, height: int) -> np.ndarray:
    """Image boxes of projected 3D boxes clipped to the image; NaN where not in front."""
    boxes = np.asarray(boxes, float).reshape(-1, 7)
    if len(boxes) == 0:
        return np.zeros((0, 4))
    uv, front = project(bx.corners_3d(boxes).reshape(-1, 3))
    uv, front = uv.reshape(-1, 8, 2), front.reshape(-1, 8).all(axis=1)
    out = np.column_stack([uv.min(1), uv.max(1)])
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0, width - 1)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0, height - 1)
    out[~front] = np.nan
    return out
