# rugslam sensor rig "ruby_lite": an 80-beam spinning lidar after the RoboSense RS-Ruby Lite,
# a 640x480 forward camera and a MEMS IMU on a ground robot. Scenarios name it with
# `sensors: ruby_lite`. Every value carries its unit in the comment above it.
# the spinning lidar
lidar:
  # number of lasers (rings), ring 0 is the lowest
  beams: 80
  # firings per revolution
  columns: 1800
  # Hz, revolutions per second
  rate_hz: 10.0
  # deg, lowest beam
  elevation_min_deg: -25.0
  # deg, highest beam
  elevation_max_deg: 15.0
  # unitless, 0 = even beam spacing, towards 1 = denser near the horizon
  horizon_concentration: 0.7
  # m, hits nearer than this are dropped
  min_range_m: 0.5
  # m, hits farther than this are dropped
  max_range_m: 150.0
  # m, std of the Gaussian range noise
  range_noise_m: 0.02
  # unitless, chance that a return is lost
  dropout: 0.01
  # unitless, relative std of the intensity noise
  intensity_noise: 0.05
# the forward camera
camera:
  # render and record images
  enabled: true
  # px, image width
  width: 640
  # px, image height
  height: 480
  # px, focal length along x
  fx: 380.0
  # px, focal length along y
  fy: 380.0
  # px, principal point x
  cx: 319.5
  # px, principal point y
  cy: 239.5
  # an image at every n-th sweep start (1 = lidar rate)
  every_n_sweeps: 1
  # deg, sun direction azimuth in map (from +x, ccw)
  sun_azimuth_deg: 35.0
  # deg, sun elevation above the horizon
  sun_elevation_deg: 50.0
  # m, distance at which haze reaches 63 %
  fog_distance_m: 120.0
  # px, an actor is visible with at least this many
  min_visible_pixels: 10
# the IMU
imu:
  # Hz, sample rate
  rate_hz: 200.0
  # m/s^2, gravity magnitude (along -z of map)
  gravity_mps2: 9.80665
  # write the true signals (no noise, no bias)
  noise_free: false
  # rad/s/sqrt(Hz), gyroscope white noise
  gyro_noise_density: 0.00017
  # m/s^2/sqrt(Hz), accelerometer white noise
  accel_noise_density: 0.002
  # rad/s^2/sqrt(Hz), gyroscope bias random walk
  gyro_bias_walk: 2.0e-05
  # m/s^3/sqrt(Hz), accelerometer bias random walk
  accel_bias_walk: 0.0003
  # rad/s, std of the gyroscope turn-on bias
  gyro_bias_init: 0.001
  # m/s^2, std of the accelerometer turn-on bias
  accel_bias_init: 0.02
# base_link -> lidar
lidar_extrinsic:
  # m, position in base_link
  xyz_m: [0.2, 0.0, 0.75]
  # deg, roll pitch yaw of the sensor body in base_link
  rpy_deg: [0.4, -0.8, 1.5]
# base_link -> imu
imu_extrinsic:
  # m, position in base_link
  xyz_m: [-0.1, 0.05, 0.25]
  # deg, roll pitch yaw of the sensor body in base_link
  rpy_deg: [0.3, -0.2, 90.0]
# base_link -> camera body (x forward); the optical frame is rotated from it
camera_extrinsic:
  # m, position in base_link
  xyz_m: [0.35, 0.0, 0.6]
  # deg, roll pitch yaw of the sensor body in base_link
  rpy_deg: [0.0, 5.0, 0.0]
