# The lidar detector as it was before the ground's fill (README, detection: "Far objects and the
# ground"): plane seeds not bounded by the slope, no neighbour fill, and the MLP weights trained on
# that ground. Make the weights first:
#   mkdir -p out/old_weights && for f in pt json; do git show d878de9:rugslam/objects/detection/weights/cluster_classifier.$f > out/old_weights/cluster_classifier.$f; done
detection:
  ground_slope_seeds: false
  ground_fill_m: 0.0
  weights: out/old_weights/cluster_classifier.pt
