"""GTSAM pieces: IMU preintegration, lidar odometry/loop factors, object landmarks, iSAM2."""
