"""rugslam: LiDAR-inertial SLAM with object tracking, prediction and clean static maps
for robots in rugged, dynamic environments."""

__version__ = "0.1.0"
