"""Camera object detection: image boxes (px) for the fusion tracker and ``detections_image.csv``.

- :mod:`.detections`: the record every detector returns, RGB decoding, NMS, the CSV;
- :mod:`.centernet`, :mod:`.shipped`: rugslam's own detector, trained on the simulator;
- :mod:`.onnx`: a user's YOLO-style ONNX model through OpenCV's dnn module;
- :mod:`.stage`: what a run calls per sweep, and the lidar -> pixel projector of the tracker.
"""

from rugslam.objects.detection.camera.detections import (
    CSV_HEADER,
    ImageDetections,
    ImageDetectionsCsv,
    ImageDetector,
    ModelError,
)
from rugslam.objects.detection.camera.stage import (
    CameraGeometry,
    CameraStage,
    camera_stage,
    make_image_detector,
)

__all__ = [
    "CSV_HEADER",
    "CameraGeometry",
    "CameraStage",
    "ImageDetections",
    "ImageDetectionsCsv",
    "ImageDetector",
    "ModelError",
    "camera_stage",
    "make_image_detector",
]
