"""Ground-truth records and their files: labels, object boxes, classes.

- ``labels/NNNNNN.label``: SemanticKITTI style, one uint32 per point in the cloud's order,
  class id in the lower 16 bits and instance id in the upper 16 (0 = static world).
- ``objects.csv``: every actor at every sweep stamp (box in map, points that hit it in that
  sweep, and its box in the image taken at that stamp).
- ``classes.yaml``: the class ids used.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.types import SemanticClass, class_name

OBJECTS_COLUMNS = (
    "stamp_ns frame id class x y z length width height yaw lidar_points visible_camera "
    "u_min v_min u_max v_max"
).split()
OBJECTS_HEADER = ",".join(OBJECTS_COLUMNS)


def encode_labels(semantic: np.ndarray, instance: np.ndarray) -> np.ndarray:
    """uint32 labels: ``class | instance << 16``."""
    return (np.asarray(semantic, np.uint32) & 0xFFFF) | (np.asarray(instance, np.uint32) << 16)


def decode_labels(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(class ids, instance ids) of uint32 labels."""
    labels = np.asarray(labels, np.uint32)
    return (labels & 0xFFFF).astype(np.int64), (labels >> 16).astype(np.int64)


def read_labels(path: str | Path) -> np.ndarray:
    """A .label file as uint32 (little-endian, as SemanticKITTI writes it)."""
    return np.fromfile(path, dtype="<u4")


def classes_yaml() -> str:
    """The class table written beside the labels."""
    lines = [
        "# SemanticKITTI-style label = class_id | (instance_id << 16); instance 0 = static world",
        "classes:",
    ]
    lines += [f"  {int(c)}: {class_name(c)}" for c in sorted(SemanticClass, key=int)]
    return "\n".join(lines) + "\n"


def box_corners(centre: np.ndarray, size: np.ndarray, yaw: float) -> np.ndarray:
    """The 8 corners (8, 3) of an upright box (centre (3,), length/width/height, yaw about z)."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    local = signs * np.asarray(size) / 2
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return local @ R.T + centre


def inside_box(
    points: np.ndarray, centre: np.ndarray, size: np.ndarray, yaw: np.ndarray, margin: float = 0.0
) -> np.ndarray:
    """Whether points (N, 3) are in upright boxes (centres (N, 3), size (3,), yaws (N,)) grown by margin m."""
    rel = points - centre
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], axis=1)
    return np.all(np.abs(local) <= np.asarray(size) / 2 + margin, axis=1)


@dataclass
class ObjectRow:
    """One line of objects.csv."""

    stamp_ns: int
    frame: int
    instance: int
    semantic: SemanticClass
    centre: np.ndarray
    size: np.ndarray
    yaw: float
    lidar_points: int
    visible_camera: bool
    box2d: np.ndarray | None  # u_min, v_min, u_max, v_max (px), None when not visible

    def format(self) -> str:
        box = (
            "" if self.box2d is None or not self.visible_camera else ",".join(f"{v:.2f}" for v in self.box2d)
        )
        values = [
            str(self.stamp_ns),
            str(self.frame),
            str(self.instance),
            class_name(self.semantic),
            *(f"{v:.6f}" for v in self.centre),
            *(f"{v:.4f}" for v in self.size),
            f"{self.yaw:.6f}",
            str(self.lidar_points),
            str(int(self.visible_camera)),
        ]
        return ",".join(values) + "," + (box if box else ",,,")
