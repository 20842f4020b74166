"""rugslam's own camera detector: the CenterNet-style network of :mod:`.centernet`, trained on
the simulator's training scenarios (sim03..sim07) by ``tools/train_camera_detector.py`` and
shipped inside the package (``camera.detector: shipped``).

The picture is scaled to the network's input (``input_width_px`` x ``input_height_px`` of the
weights' JSON, 320 x 240 for the shipped ones: a 640 x 480 camera is halved) keeping its aspect,
padded at the right / bottom, and the boxes are scaled back. Classes: person and trolley.

Weights are a state_dict (``camera_centernet.pt``, ``torch.load(weights_only=True)``, no pickled
code) beside a JSON with the network's widths, the input size, the class names and how it was
trained. A missing, unreadable or mismatched file is one :class:`ModelError` line, raised when
the detector is built, before any bag is read.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rugslam.config import CameraDetectionConfig
from rugslam.io.weights import meta_path, read_weights
from rugslam.objects.detection.camera.centernet import build_network, decode
from rugslam.objects.detection.camera.detections import (
    CLASS_IDS,
    ImageDetections,
    ModelError,
    clip_boxes,
    nms_per_class,
)

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "camera_centernet.pt"
#: Output classes, in the network's heatmap order.
CLASS_NAMES = ("person", "trolley")


def to_input(rgb: np.ndarray, width: int, height: int) -> tuple[np.ndarray, float]:
    """(1, 3, height, width) float32 in 0..1 of ``rgb`` scaled to fit (aspect kept, zero padding
    right and bottom) and the scale (network px per image px)."""
    h, w = rgb.shape[:2]
    scale = min(width / w, height / h)
    new_w, new_h = max(1, round(w * scale)), max(1, round(h * scale))
    canvas = np.zeros((height, width, 3), np.uint8)
    # area averaging: what the training images went through (640 x 480 renders halved)
    canvas[:new_h, :new_w] = cv2.resize(rgb, (new_w, new_h), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(canvas.transpose(2, 0, 1)[None], np.float32) / 255.0, scale


def load_network(path: str | Path | None = None) -> tuple[Any, dict]:
    """The trained network (eval mode) and its JSON; any problem is one ModelError line."""
    path = Path(path).expanduser() if path is not None else DEFAULT_WEIGHTS
    meta_file = meta_path(path)
    state, meta = read_weights(path, ModelError, "camera detector")
    try:
        classes = tuple(meta["class_names"])
        widths, neck = tuple(int(w) for w in meta["widths"]), int(meta["neck"])
        int(meta["input_width_px"]), int(meta["input_height_px"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ModelError(f"{meta_file}: malformed ({type(exc).__name__}: {exc})") from None
    if classes != CLASS_NAMES:
        raise ModelError(f"{meta_file}: trained for classes {list(classes)}, not {list(CLASS_NAMES)}")
    net = build_network(len(classes), widths, neck)
    try:
        net.load_state_dict(state, strict=True)
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()
        reason = first[1].strip() if len(first) > 1 else type(exc).__name__
        raise ModelError(
            f"{path}: tensors do not fit the network of {meta_file.name} ({reason[:160]})"
        ) from None
    return net.eval(), meta


class ShippedDetector:
    """Person and trolley boxes from rugslam's CenterNet-style network (``camera.detector: shipped``)."""

    def __init__(self, cfg: CameraDetectionConfig):
        self.cfg = cfg
        self.net, self.meta = load_network(cfg.shipped_weights)
        self.width, self.height = int(self.meta["input_width_px"]), int(self.meta["input_height_px"])
        self.class_ids = np.array([CLASS_IDS[c] for c in CLASS_NAMES], np.int64)

    def heads(self, rgb: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
        """The network's outputs for one RGB picture (heat as probabilities) and its input scale."""
        import torch

        blob, scale = to_input(rgb, self.width, self.height)
        threads = torch.get_num_threads()
        torch.set_num_threads(self.cfg.shipped_threads)  # for this pass only: others keep theirs
        try:
            with torch.inference_mode():
                out = self.net(torch.from_numpy(blob))
        finally:
            torch.set_num_threads(threads)
        return {
            "heat": torch.sigmoid(out["heat"][0]).numpy(),
            "size": out["size"][0].numpy(),
            "offset": out["offset"][0].numpy(),
        }, scale

    def detect(self, rgb: np.ndarray) -> ImageDetections:
        """Detections in an RGB picture (H, W, 3) uint8, in its pixels."""
        out, scale = self.heads(rgb)
        boxes, scores, cls = decode(out["heat"], out["size"], out["offset"], self.cfg.min_score)
        if len(scores) == 0:
            return ImageDetections.empty()
        boxes = clip_boxes(boxes / scale, rgb.shape[1], rgb.shape[0])
        dets = ImageDetections(boxes, scores, self.class_ids[cls])
        # peaks are one per object already; NMS only drops a second peak on the same object
        return nms_per_class(dets, self.cfg.nms_iou)
