"""Detections simulated from the simulator's ground truth, for lidar and image separately.

Per sweep, from :class:`rugslam.objects.detection.sim_truth.SimTruth`:
- lidar: each actor hit by n > 0 points is detected with probability
  (1 - miss_rate) * (1 - exp(-n / miss_points)) (a few points make a miss likely; n = 0 is
  always a miss); its box is moved from ``map`` into the lidar frame with T_map_lidar^-1, its
  centre and heading get Gaussian noise; then Poisson-many false boxes, uniform within a
  ground range, with a random dynamic class and that class's typical size;
- image: each actor the image shows is detected with probability 1 - miss_rate, its 2D box
  edges get Gaussian noise (clipped to the image); then Poisson-many false boxes, uniform in
  the image, sized like a random true box of the recording;
- both: with probability ``class_confusion`` a detection carries another dynamic class.
Scores are 1 for every detection (the simulated detector has no confidence to offer). Lidar
and image draw from independent streams of one seed, so changing one sensor's parameters does
not change the other's detections. With every rate and noise at zero the output is the truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rugslam.config import SimDetectorConfig
from rugslam.geometry import transform_points, wrap_angle, yaw_of
from rugslam.objects.detection.sim_truth import SimObjects, SimTruth
from rugslam.objects.tracking import boxes as bx
from rugslam.types import DYNAMIC_CLASSES, Box3D, Detection, FrameDetections


@dataclass
class SimDetectionFrame:
    """One sweep's simulated detections and where each came from (actor id, 0 = false positive)."""

    frame: int
    stamp_ns: int
    T_map_lidar: np.ndarray  # (4, 4)
    lidar: list[Detection]  # 3D boxes in the lidar frame
    lidar_source: np.ndarray  # (N,) int64
    image: list[Detection] | None  # 2D boxes; None when the recording has no camera
    image_source: np.ndarray  # (K,) int64

    def frame_detections(self) -> FrameDetections:
        """The trackers' input (lidar-frame boxes; pass T_map_lidar to track in ``map``)."""
        return FrameDetections.from_detections(self.stamp_ns, self.lidar, self.image)


#: The fields that make detections imperfect (rates, counts and noise); zero means the truth.
NOISE_FIELDS = (
    "lidar_miss_rate",
    "lidar_miss_points",
    "lidar_false_positives",
    "lidar_position_std_m",
    "lidar_yaw_std_rad",
    "lidar_class_confusion",
    "image_miss_rate",
    "image_false_positives",
    "image_box_std_px",
    "image_class_confusion",
)


def perfect(cfg: SimDetectorConfig | None = None) -> SimDetectorConfig:
    """``cfg`` (default: the defaults) with every miss, false positive and noise set to zero."""
    return (cfg or SimDetectorConfig()).model_copy(update=dict.fromkeys(NOISE_FIELDS, 0.0))


def map_to_lidar(boxes_map: np.ndarray, T_map_lidar: np.ndarray) -> np.ndarray:
    """Boxes (N, 7) from ``map`` into the lidar frame; the inverse of ``frames.transform_boxes``.

    The heading loses the lidar's yaw in ``map`` (boxes stay upright: detectors report them so).
    """
    T_lidar_map = np.linalg.inv(T_map_lidar)
    out = np.array(boxes_map, float, copy=True).reshape(-1, 7)
    out[:, :3] = transform_points(T_lidar_map, out[:, :3])
    out[:, bx.YAW] = wrap_angle(out[:, bx.YAW] - yaw_of(T_map_lidar))
    return out


def lidar_detect_probability(points: np.ndarray, miss_rate: float, miss_points: float) -> np.ndarray:
    """Chance that an actor hit by ``points`` lidar points is detected (0 when no point hits it)."""
    n = np.asarray(points, float)
    few = np.exp(-n / miss_points) if miss_points > 0 else np.zeros_like(n)
    return np.where(n > 0, (1.0 - miss_rate) * (1.0 - few), 0.0)


class SimDetector:
    """Seeded detection generator over a recording's ground truth."""

    def __init__(self, cfg: SimDetectorConfig, classes: Sequence[int] = tuple(DYNAMIC_CLASSES)) -> None:
        self.cfg = cfg
        self.classes = np.asarray([int(c) for c in classes], np.int64)

    def _confuse(self, labels: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
        """Replace each label with probability ``rate`` by a uniformly chosen other class."""
        out = labels.copy()
        flip = rng.random(len(labels)) < rate
        if len(self.classes) < 2:
            return out
        for i in np.flatnonzero(flip):
            others = self.classes[self.classes != labels[i]]
            out[i] = rng.choice(others)
        return out

    def detect(self, truth: SimTruth) -> list[SimDetectionFrame]:
        """The detections of every sweep of a recording."""
        lidar_rng, image_rng = (
            np.random.default_rng(s) for s in np.random.SeedSequence(self.cfg.seed).spawn(2)
        )
        sizes = _class_sizes(truth.objects, self.classes)
        seen = truth.objects.visible & ~np.isnan(truth.objects.box2d).any(axis=1)
        b = truth.objects.box2d[seen]
        box_shapes = (
            np.column_stack([b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]]) if len(b) else np.array([[40.0, 80.0]])
        )
        order = np.argsort(truth.objects.frame, kind="stable")
        starts = np.searchsorted(truth.objects.frame[order], np.arange(len(truth) + 1))
        frames = []
        for k in range(len(truth)):
            rows = truth.objects.select(order[starts[k] : starts[k + 1]])
            T = truth.T_map_lidar[k]
            stamp = int(truth.stamps_ns[k])
            lidar, lidar_src = self._lidar(rows, T, stamp, sizes, lidar_rng)
            image, image_src = None, np.zeros(0, np.int64)
            if truth.camera is not None:
                image, image_src = self._image(
                    rows, stamp, truth.camera.width, truth.camera.height, box_shapes, image_rng
                )
            frames.append(SimDetectionFrame(k, stamp, T, lidar, lidar_src, image, image_src))
        return frames

    def _lidar(
        self, rows: SimObjects, T_map_lidar: np.ndarray, stamp_ns: int, sizes: dict[int, np.ndarray],
        rng: np.random.Generator,
    ) -> tuple[list[Detection], np.ndarray]:  # fmt: skip
        c = self.cfg
        hit = rng.random(len(rows)) < lidar_detect_probability(
            rows.lidar_points, c.lidar_miss_rate, c.lidar_miss_points
        )
        boxes = map_to_lidar(rows.boxes[hit], T_map_lidar)
        boxes[:, :3] += rng.normal(0.0, 1.0, (len(boxes), 3)) * c.lidar_position_std_m
        boxes[:, bx.YAW] = wrap_angle(
            boxes[:, bx.YAW] + rng.normal(0.0, 1.0, len(boxes)) * c.lidar_yaw_std_rad
        )
        labels = self._confuse(rows.classes[hit], c.lidar_class_confusion, rng)
        # false positives: uniform over a disc of the ground range, near the actors' heights
        n_fp = int(rng.poisson(c.lidar_false_positives))
        r = c.lidar_false_positive_range_m * np.sqrt(rng.random(n_fp))
        phi = rng.uniform(-np.pi, np.pi, n_fp)
        fp_labels = rng.choice(self.classes, n_fp) if n_fp else np.zeros(0, np.int64)
        fp_size = np.array([sizes[int(k)] for k in fp_labels]).reshape(-1, 3)
        z = rng.uniform(-1.5, 0.5, n_fp)
        fp = np.column_stack([r * np.cos(phi), r * np.sin(phi), z, rng.uniform(-np.pi, np.pi, n_fp), fp_size])
        all_boxes = np.vstack([boxes, fp.reshape(-1, 7)])
        all_labels = np.concatenate([labels, fp_labels]).astype(np.int64)
        dets = [
            Detection(
                stamp_ns, int(lab), 1.0, Box3D(center=b[:3].copy(), size=b[4:7].copy(), yaw=float(b[3]))
            )
            for b, lab in zip(all_boxes, all_labels, strict=True)
        ]
        return dets, np.concatenate([rows.ids[hit], np.zeros(n_fp, np.int64)])

    def _image(
        self, rows: SimObjects, stamp_ns: int, width: int, height: int, shapes: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[list[Detection], np.ndarray]:  # fmt: skip
        c = self.cfg
        shown = rows.visible & ~np.isnan(rows.box2d).any(axis=1)
        hit = shown & (rng.random(len(rows)) >= c.image_miss_rate)
        boxes = rows.box2d[hit] + rng.normal(0.0, 1.0, (int(hit.sum()), 4)) * c.image_box_std_px
        labels = self._confuse(rows.classes[hit], c.image_class_confusion, rng)
        n_fp = int(rng.poisson(c.image_false_positives))
        wh = shapes[rng.integers(0, len(shapes), n_fp)]
        centre = rng.random((n_fp, 2)) * [width - 1, height - 1]
        fp = np.column_stack([centre - wh / 2, centre + wh / 2]).reshape(-1, 4)
        fp_labels = rng.choice(self.classes, n_fp) if n_fp else np.zeros(0, np.int64)
        all_boxes = _clip_boxes(np.vstack([boxes, fp]), width, height)
        all_labels = np.concatenate([labels, fp_labels]).astype(np.int64)
        dets = [
            Detection(stamp_ns, int(lab), 1.0, box2d=b.copy())
            for b, lab in zip(all_boxes, all_labels, strict=True)
        ]
        return dets, np.concatenate([rows.ids[hit], np.zeros(n_fp, np.int64)])


def _clip_boxes(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """Edges in order (min <= max) and inside the image."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    u = np.clip(np.sort(b[:, [0, 2]], axis=1), 0, width - 1)
    v = np.clip(np.sort(b[:, [1, 3]], axis=1), 0, height - 1)
    return np.column_stack([u[:, 0], v[:, 0], u[:, 1], v[:, 1]])


def _class_sizes(objects: SimObjects, classes: np.ndarray) -> dict[int, np.ndarray]:
    """Median (length, width, height) of each class's true boxes; a person's size when absent."""
    out = {}
    for c in classes.tolist():
        sel = objects.classes == c
        out[c] = np.median(objects.boxes[sel, 4:7], axis=0) if sel.any() else np.array([0.35, 0.6, 1.75])
    return out
