# the local-map rebuild from the newest 3 keyframes of each 2 m cell (LIO-SAM-style keyframe
# density) instead of every keyframe within map_radius_m: opt-in, measured on a long recording
# (README, "A long recording")
slam:
  map_rebuild_cell_m: 2.0
  map_rebuild_per_cell: 3
