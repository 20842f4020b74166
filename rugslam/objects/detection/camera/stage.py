"""The camera stage of a run: image detections per sweep and the projector the fusion tracker uses.

Built once per bag from what the bag says about its camera: the image and camera_info topics
the plan chose (:class:`rugslam.io.frames.SensorTopics`), the first CameraInfo's intrinsics,
and ``T_camera_lidar`` from /tf_static (the image's header frame, normally the optical frame,
looked up against the lidar's). Whatever of that is missing or unusable (no camera, no or
uncalibrated CameraInfo, no transform chain) costs one warning and the run is lidar-only; an
image that does not decode costs one warning (once per run) and that sweep is a lidar-only
frame. The detector model itself is loaded before the bag (:func:`make_image_detector`): a
missing or corrupt model is an error, not a warning.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from rugslam.config import CameraDetectionConfig, TrackingConfig
from rugslam.errors import BagError
from rugslam.io.camera_info import camera_info_from_msg
from rugslam.objects.detection.camera.detections import (
    ImageDecodeError,
    ImageDetections,
    ImageDetector,
    to_rgb,
)
from rugslam.objects.tracking.projection import Projector
from rugslam.types import CameraInfo, FrameDetections, Image

log = logging.getLogger(__name__)

#: m, points nearer than this in front of the optical centre count as behind the camera.
NEAR_M = 0.05


def make_image_detector(cfg: CameraDetectionConfig) -> ImageDetector | None:
    """The configured image detector (None for ``detector: none``); ModelError when it cannot load."""
    if cfg.detector == "none":
        return None
    if cfg.detector == "shipped":
        from rugslam.objects.detection.camera.shipped import ShippedDetector

        return ShippedDetector(cfg)
    from rugslam.objects.detection.camera.onnx import OnnxDetector

    return OnnxDetector(cfg)


@dataclass
class CameraGeometry:
    """A calibrated camera and where it sits relative to the lidar.

    ``T_camera_lidar`` maps lidar-frame points into the camera's optical frame (z forward,
    x right, y down); ``info.K`` and ``info.D`` (plumb_bob / rational_polynomial, as OpenCV's
    model) take them to pixels.
    """

    info: CameraInfo
    T_camera_lidar: np.ndarray

    def project(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) of lidar-frame points (N, 3), and whether each is in front of the camera (N,).

        This is the ``Projector`` of :class:`~rugslam.objects.tracking.fusion.FusionTracker`
        (its ``project`` argument, given sensor = lidar frame points).
        """
        xyz = np.asarray(xyz, float).reshape(-1, 3)
        cam = xyz @ self.T_camera_lidar[:3, :3].T + self.T_camera_lidar[:3, 3]
        front = cam[:, 2] > NEAR_M
        z = np.where(front, cam[:, 2], NEAR_M)  # finite pixels behind too; the mask says they are not seen
        D = np.asarray(self.info.D, float).reshape(-1)
        if len(D) == 0 or not np.any(D):
            K = self.info.K
            uv = np.column_stack([K[0, 0] * cam[:, 0] / z + K[0, 2], K[1, 1] * cam[:, 1] / z + K[1, 2]])
            uv[:, 0] += K[0, 1] * cam[:, 1] / z  # skew, zero for almost every camera
            return uv, front
        pts = np.column_stack([cam[:, :2], z]).astype(np.float64).reshape(-1, 1, 3)
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.info.K.astype(np.float64), D)
        return uv.reshape(-1, 2), front


class CameraStage:
    """Per sweep: the image's detections (or None: a lidar-only frame); once: the tracker's projector.

    Wiring (see the module docstring): ``stage = camera_stage(bag, plan.topics, cfg.camera,
    detector, plan.lidar_frame)``; ``FusionTracker(stage.tracking_config(cfg.tracking),
    project=stage.projector)``; per frame ``found = stage.detect(frame.image)`` then
    ``stage.attach(detections, found)`` before ``tracker.step``.
    """

    def __init__(self, detector: ImageDetector | None, geometry: CameraGeometry | None, source: str = "bag"):
        self.detector = detector if geometry is not None else None
        self.geometry = geometry if detector is not None else None
        self.source = source
        self.warned: set[str] = set()

    @property
    def enabled(self) -> bool:
        """Whether images are detected at all (False: the whole run is lidar-only)."""
        return self.detector is not None

    @property
    def projector(self) -> Projector | None:
        """Lidar-frame points -> pixels for the fusion tracker; None when the run is lidar-only."""
        return self.geometry.project if self.geometry is not None else None

    def tracking_config(self, tracking: TrackingConfig) -> TrackingConfig:
        """``tracking`` with the image size the tracker clips projected boxes to set from CameraInfo."""
        if self.geometry is None:
            return tracking
        info = self.geometry.info
        size = {"image_width_px": int(info.width), "image_height_px": int(info.height)}
        return tracking.model_copy(update=size)

    def detect(self, image: Image | None) -> ImageDetections | None:
        """The image's detections in its own pixels; None where this sweep has no usable image."""
        if self.detector is None or image is None:
            return None
        try:
            rgb = to_rgb(image)
        except ImageDecodeError as exc:
            self._warn_once("decode", f"{self.source}: {exc}; such sweeps are lidar-only frames")
            return None
        info = self.geometry.info if self.geometry is not None else None
        if info is not None and rgb.shape[:2] != (info.height, info.width):
            self._warn_once(
                "size",
                f"{self.source}: image of {rgb.shape[1]}x{rgb.shape[0]} px does not match its CameraInfo "
                f"({info.width}x{info.height}); such sweeps are lidar-only frames",
            )
            return None
        return self.detector.detect(rgb)

    @staticmethod
    def attach(det: FrameDetections, found: ImageDetections | None) -> FrameDetections:
        """``det`` with the image boxes and scores of ``found`` (None leaves it a lidar-only frame)."""
        if found is None:
            return replace(det, image_boxes=None, image_scores=None)
        return replace(det, image_boxes=np.asarray(found.boxes, float).reshape(-1, 4),
                       image_scores=np.asarray(found.scores, float).reshape(-1))  # fmt: skip

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self.warned:
            self.warned.add(key)
            log.warning(text)


def camera_stage(
    bag: Any,
    topics: Any,
    cfg: CameraDetectionConfig,
    detector: ImageDetector | None,
    lidar_frame: str | None = None,
) -> CameraStage:
    """The camera stage of a bag (a :class:`~rugslam.io.bag_reader.BagReader`) for the planned
    topics (:class:`~rugslam.io.frames.SensorTopics`); lidar-only, with one warning, where the
    bag's camera cannot be used. ``detector`` comes from :func:`make_image_detector`;
    ``lidar_frame`` (default: the first sweep's header frame) is the frame of the boxes the
    tracker projects."""
    source = str(getattr(bag, "path", "bag"))
    if detector is None or cfg.detector == "none":
        return CameraStage(None, None, source)
    if lidar_frame is None and topics.lidar is not None:
        first = _first(bag, topics.lidar)
        lidar_frame = first.header.frame_id if first is not None else None
    geometry, problem = _geometry(bag, topics, lidar_frame)
    if geometry is None:
        log.warning("%s: %s: running lidar-only (no image detections)", source, problem)
    return CameraStage(detector, geometry, source)


def _geometry(bag: Any, topics: Any, lidar_frame: str | None) -> tuple[CameraGeometry | None, str]:
    """The camera's geometry, or None and what is missing."""
    if topics.camera is None:
        return None, "no camera topic (sensor_msgs/Image)"
    if topics.camera_info is None:
        return None, f"no CameraInfo topic for camera {topics.camera!r}"
    info_msg = _first(bag, topics.camera_info)
    if info_msg is None:
        return None, f"CameraInfo topic {topics.camera_info!r} has no messages"
    try:
        info = camera_info_from_msg(info_msg)
    except BagError as exc:
        return None, str(exc)
    K = info.K
    if info.width <= 0 or info.height <= 0 or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        size = f"{info.width}x{info.height}"
        return None, f"CameraInfo on {topics.camera_info!r} is unusable ({size} px, K {K.ravel().tolist()})"
    image_msg = _first(bag, topics.camera)
    camera_frame = (image_msg.header.frame_id if image_msg is not None else "") or info.frame_id
    camera_frame = camera_frame.lstrip("/")
    if lidar_frame is None:
        return None, "the lidar frame is unknown"
    if camera_frame == lidar_frame.lstrip("/"):
        return CameraGeometry(info, np.eye(4)), ""
    try:
        T = bag.transform_tree().lookup(camera_frame, lidar_frame.lstrip("/"))
    except BagError as exc:
        return None, f"no /tf_static transform {camera_frame} <- {lidar_frame} ({exc})"
    return CameraGeometry(info, T), ""


def _first(bag: Any, topic: str) -> Any:
    for _, _, msg in bag.messages([topic]):
        return msg
    return None
