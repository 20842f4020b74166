"""Objects: detection (lidar, camera, fusion), tracking, prediction."""
