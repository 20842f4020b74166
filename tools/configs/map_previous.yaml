# The clean map's settings before the retroactive cleaning became the default (for before /
# after comparisons: tools/map_replay.py replay CAPTURE OUT --config this file).
mapping:
  delay_sweeps: 5
  free_future_sweeps: null
  mover_backward_horizon_s: null
  mover_forward_horizon_s: null
  bridge_max_gap_s: 0.0
  floor_margin_m: 0.3
