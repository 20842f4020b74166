# opt-in: registration's cost follows the count of registration points (README, after
# "Loop closures always verify with GICP"): at most this many a sweep, an even subset
slam:
  source_max_points: 12000
