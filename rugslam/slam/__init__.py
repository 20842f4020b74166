"""LiDAR-inertial odometry: deskew, registration, keyframes, loop closure, the odometry loop."""
