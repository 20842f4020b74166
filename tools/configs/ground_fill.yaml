# Opt-in: the ground with slope-bounded plane seeds and the 1.5 m neighbour fill (README, detection:
# "Far objects and the ground"), with MLP weights trained on that ground. Make the weights first:
#   python tools/train_cluster_classifier.py --work /tmp/data/det_train --epochs 200 \
#       --config tools/configs/ground_fill.yaml -o out/w_fill/cluster_classifier.pt
detection:
  ground_slope_seeds: true
  ground_fill_m: 1.5
  weights: out/w_fill/cluster_classifier.pt
