# the odometry with the incremental VGICP voxel map (KISS-ICP-style, bounded by the last
# map_radius_m of travel) instead of the GICP target rebuilt from the local map: compared
# on a long recording with tools/profile_growth.py (README, "A long recording")
slam:
  registration_method: vgicp
