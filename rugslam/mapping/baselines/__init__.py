"""Dynamic-point removal baselines, run through the same outputs as rugslam (labels + static map)."""
