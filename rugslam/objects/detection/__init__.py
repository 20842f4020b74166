"""Object detection: for now, detections simulated from the simulator's ground truth."""

from rugslam.objects.detection.sim_detections import SimDetectionFrame, SimDetector
from rugslam.objects.detection.sim_truth import SimTruth, SimTruthError, read_truth

__all__ = ["SimDetectionFrame", "SimDetector", "SimTruth", "SimTruthError", "read_truth"]
