"""3D multi-object tracking: the paper's fusion tracker and the AB3DMOT baseline.

Both take one :class:`FrameDetections` per frame and return a :class:`TrackReport`.
"""

from rugslam.objects.tracking.ab3dmot import Ab3dmot, Ab3dmotSettings
from rugslam.objects.tracking.fusion import FusionTracker
from rugslam.types import FrameDetections, TrackReport

__all__ = ["Ab3dmot", "Ab3dmotSettings", "FrameDetections", "FusionTracker", "TrackReport"]
