# the PointNet weights were trained on the ground before its fill (README, "Far objects and the ground")
detection: {classifier: pointnet, ground_slope_seeds: false, ground_fill_m: 0.0}
mapping: {detection_min_score: 0.3}
