# rugslam simulator scenario (load with `rugslam sim NAME` or `rugslam sim FILE.yaml`).
# Every value carries its unit in the comment above it.
# scenario name
name: demo
# random seed of world, motion and sensor noise
seed: 7
# s, simulated time
duration_s: 12.0
# ns since the epoch, stamp of the first sweep
start_time_ns: 1700000000000000000
# the ground
terrain:
  # m, side of the square terrain centred on the origin
  size_m: 160.0
  # m, grid spacing of the terrain mesh
  mesh_resolution_m: 0.5
  # m, height amplitude of the coarsest octave
  amplitude_m: 2.2
  # m, wavelength of the coarsest octave
  base_wavelength_m: 80.0
  # number of octaves (each halves the wavelength)
  octaves: 5
  # unitless, amplitude ratio between octaves
  persistence: 0.45
  # number of random plane waves summed per octave
  waves_per_octave: 8
  # 1/ha, density of Gaussian bumps and mounds
  bumps_per_ha: 10.0
  # m, range of bump heights
  bump_height_m: [0.3, 1.0]
  # m, range of bump radii (Gaussian sigma)
  bump_radius_m: [1.0, 3.0]
  # number of straight ditches across the terrain
  ditches: 3
  # m, range of ditch depths
  ditch_depth_m: [0.5, 1.2]
  # m, range of ditch half-widths (Gaussian sigma)
  ditch_width_m: [0.8, 2.0]
  # m, range of ditch lengths
  ditch_length_m: [30.0, 80.0]
# trees, bushes, rocks
vegetation:
  # 1/ha, tree density
  trees_per_ha: 300.0
  # unitless, share of cone-canopy trees
  conifer_fraction: 0.5
  # m, range of tree heights
  tree_height_m: [6.0, 18.0]
  # m, range of trunk radii
  trunk_radius_m: [0.12, 0.35]
  # m, range of canopy radii
  canopy_radius_m: [1.2, 3.5]
  # 1/ha, bush density (ellipsoids)
  bushes_per_ha: 300.0
  # m, range of bush radii
  bush_radius_m: [0.3, 1.0]
  # 1/ha, density of sparse low plants (cones)
  sparse_per_ha: 1500.0
  # m, range of sparse-plant heights
  sparse_height_m: [0.15, 0.5]
  # 1/ha, rock density
  rocks_per_ha: 60.0
  # m, range of rock radii
  rock_radius_m: [0.2, 0.8]
  # m, no trunk, bush or rock closer than this to an actor's route
  path_clearance_m: 1.2
# moving objects
actors:
  # number of pedestrians (actor 1 is the one the robot follows)
  persons: 3
  # number of trolleys
  trolleys: 1
  # m, pedestrian box length (along heading), width, height
  person_size_m: [0.35, 0.6, 1.75]
  # m, trolley box length (along heading), width, height
  trolley_size_m: [1.2, 0.7, 1.0]
  # m/s, range of pedestrian cruise speeds
  person_speed_mps: [0.6, 1.6]
  # m/s, range of trolley cruise speeds
  trolley_speed_mps: [0.5, 1.3]
  # s, range of durations at one cruise speed
  segment_duration_s: [2.0, 6.0]
  # unitless, chance that a segment is a stop
  stop_probability: 0.2
  # s, range of stop durations
  stop_duration_s: [1.0, 4.0]
  # s, time to change from one speed to the next (smooth)
  ramp_s: 1.0
  # m, length of each actor's route
  route_length_m: 120.0
  # m, spacing of the random route waypoints
  waypoint_spacing_m: 8.0
  # deg, std of the heading change between waypoints
  turn_std_deg: 30.0
  # m, range of the other actors' distance from the route
  spread_m: [3.0, 10.0]
  # m, the other actors start beside this first stretch of actor 1's route
  start_stretch_m: 25.0
# the robot's motion
robot:
  # m, arc length kept behind the followed actor
  follow_distance_m: 5.0
  # m, base_link above the terrain under the robot
  base_height_m: 0.3
  # m, wheelbase length and track width the attitude is fitted over
  footprint_m: [1.0, 0.7]
  # s, spacing of the trajectory spline knots
  knot_interval_s: 0.1
  # m, amplitude of the vertical vibration
  vibration_z_m: 0.003
  # deg, amplitude of the roll and pitch vibration
  vibration_rp_deg: 0.25
  # Hz, range of the vibration frequencies
  vibration_hz: [2.0, 6.0]
# sensor rig (or the name of one): configs/sensors/ruby_lite.yaml
sensors: ruby_lite
