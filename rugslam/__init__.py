"""rugslam: LiDAR-inertial SLAM with object tracking, prediction and clean static maps
for robots in rugged, dynamic environments.

The main entry points load lazily (``import rugslam`` stays light; gtsam, open3d and torch
are imported when first used)::

    import rugslam
    cfg = rugslam.load_config()            # or load_config("my.yaml")
    run = rugslam.run_map("bag/", "out/", cfg)        # what `rugslam map` does
    with rugslam.open_bag("bag/") as bag:             # the same loop, step by step
        pipeline = rugslam.Pipeline.from_bag(bag, cfg)
        for frame in pipeline.frames(bag):
            result = pipeline.step(frame)             # FrameResult: pose, motion, points()
        # or: for result in pipeline.stream(pipeline.frames(bag)), the same results, as rugslam map
    results = pipeline.results()                      # Results: pose_at(stamp_ns), raw_map()
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "Config": "rugslam.config",
    "load_config": "rugslam.config",
    "Odometry": "rugslam.slam.odometry",
    "run_map": "rugslam.pipeline",
    "Pipeline": "rugslam.pipeline",
    "FrameResult": "rugslam.pipeline",
    "Results": "rugslam.results",
    "open_bag": "rugslam.io.bag_reader",
    "iter_frames": "rugslam.io.frames",
    "find_topics": "rugslam.io.frames",
    "FusionTracker": "rugslam.objects.tracking.fusion",
    "Predictor": "rugslam.objects.prediction.predictor",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'rugslam' has no attribute {name!r}")
