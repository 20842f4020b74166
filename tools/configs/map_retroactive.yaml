# The clean map's retroactive cleaning, chosen on the training scenarios sim03..sim05
# (tools/map_replay.py grid): a 2 s delay (20 sweeps), so that a track confirmed late, or
# found again after a loss (bridged), cleans the sweeps before it; movers' boxes reach 2 s
# back and forward; boxes reach 0.5 m below (feet on slopes); the free-space test keeps its
# 5 later sweeps, as with the default delay (more of them cost static voxels).
mapping:
  delay_sweeps: 20
  free_future_sweeps: 5
  mover_backward_horizon_s: 2.0
  mover_forward_horizon_s: 2.0
  bridge_max_gap_s: 4.0
  floor_margin_m: 0.5
