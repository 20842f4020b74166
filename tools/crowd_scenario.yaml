# A crowded variant of the training scenario sim03 (30 persons, 10 trolleys, 1.5-8 m from the route):
# the scene of the README's movers-out-of-registration measurement.
#   rugslam sim tools/crowd_scenario.yaml -o out/crowd --duration 20
name: crowd03
seed: 103
duration_s: 120.0
start_time_ns: 1700000000000000000
terrain:
  size_m: 300.0
  mesh_resolution_m: 0.5
  amplitude_m: 1.8
  base_wavelength_m: 80.0
  octaves: 5
  persistence: 0.45
  waves_per_octave: 8
  bumps_per_ha: 10.0
  bump_height_m:
  - 0.3
  - 1.0
  bump_radius_m:
  - 1.0
  - 3.0
  ditches: 8
  ditch_depth_m:
  - 0.5
  - 1.2
  ditch_width_m:
  - 0.8
  - 2.0
  ditch_length_m:
  - 30.0
  - 80.0
vegetation:
  trees_per_ha: 200.0
  conifer_fraction: 0.5
  tree_height_m:
  - 6.0
  - 18.0
  trunk_radius_m:
  - 0.12
  - 0.35
  canopy_radius_m:
  - 1.2
  - 3.5
  bushes_per_ha: 300.0
  bush_radius_m:
  - 0.3
  - 1.0
  sparse_per_ha: 1500.0
  sparse_height_m:
  - 0.15
  - 0.5
  rocks_per_ha: 60.0
  rock_radius_m:
  - 0.2
  - 0.8
  path_clearance_m: 1.2
actors:
  persons: 30
  trolleys: 10
  person_size_m:
  - 0.35
  - 0.6
  - 1.75
  trolley_size_m:
  - 1.2
  - 0.7
  - 1.0
  person_speed_mps:
  - 0.6
  - 1.6
  trolley_speed_mps:
  - 0.5
  - 1.3
  segment_duration_s:
  - 2.0
  - 6.0
  stop_probability: 0.2
  stop_duration_s:
  - 1.0
  - 4.0
  ramp_s: 1.0
  route_length_m: 400.0
  waypoint_spacing_m: 8.0
  turn_std_deg: 30.0
  spread_m:
  - 1.5
  - 8.0
  start_stretch_m: 60.0
robot:
  follow_distance_m: 5.0
  base_height_m: 0.3
  footprint_m:
  - 1.0
  - 0.7
  knot_interval_s: 0.1
  vibration_z_m: 0.003
  vibration_rp_deg: 0.25
  vibration_hz:
  - 2.0
  - 6.0
sensors: ruby_lite
