"""Scenario and sensor-rig models: everything the simulator reads, with units.

A scenario file (``configs/sim/NAME.yaml``) describes the world (terrain, vegetation), the
actors, the robot and names a sensor rig (``configs/sensors/NAME.yaml``). Loading resolves the
rig name into the rig's parameters, so a validated :class:`Scenario` is self-contained and
its YAML (:func:`scenario_yaml`) loads again to the same scenario.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field, model_validator

from rugslam.config import CONFIG_DIR, Section, load_yaml, to_yaml, validate
from rugslam.errors import ConfigError

SCENARIO_DIR = CONFIG_DIR / "sim"
SENSOR_DIR = CONFIG_DIR / "sensors"

Range = tuple[float, float]

#: s, the longest simulated run: trajectories (IMU poses at 200 Hz) are precomputed for the whole
#: duration, 0.8 GB for an hour (measured), so the bound keeps `--duration 1e12` from exhausting
#: memory.
MAX_DURATION_S = 3600.0

#: Largest sizes one run may ask for: each value alone is bounded by a model field, but their
#: products (cells of a 5 km terrain at 1 cm, points of a 10^6-beam lidar) are what take memory.
#: The shipped scenarios use less than a tenth of each (sim00: 9 % of the terrain cells).
WORK_LIMITS = {
    "terrain mesh cells": 4e6,
    "vegetation objects": 5e5,
    "lidar points per sweep": 4e6,
    "camera pixels": 1e7,
    "IMU samples": 2e6,  # about 1 kB each while recording
    "trajectory spline knots": 1e6,
    "actors": 1000,
    "route waypoints per actor": 1e6,
}


# ---------------------------------------------------------------------------------------
# world


class TerrainSpec(Section):
    """Rugged terrain: a multi-octave sum of plane waves plus bumps and ditches."""

    size_m: float = Field(300.0, gt=10, description="m, side of the square terrain centred on the origin")
    mesh_resolution_m: float = Field(0.5, gt=0, description="m, grid spacing of the terrain mesh")
    amplitude_m: float = Field(2.5, ge=0, description="m, height amplitude of the coarsest octave")
    base_wavelength_m: float = Field(80.0, gt=0, description="m, wavelength of the coarsest octave")
    octaves: int = Field(5, ge=1, le=8, description="number of octaves (each halves the wavelength)")
    persistence: float = Field(0.45, gt=0, le=1, description="unitless, amplitude ratio between octaves")
    waves_per_octave: int = Field(8, ge=1, description="number of random plane waves summed per octave")
    bumps_per_ha: float = Field(10.0, ge=0, description="1/ha, density of Gaussian bumps and mounds")
    bump_height_m: Range = Field((0.3, 1.0), description="m, range of bump heights")
    bump_radius_m: Range = Field((1.0, 3.0), description="m, range of bump radii (Gaussian sigma)")
    ditches: int = Field(8, ge=0, description="number of straight ditches across the terrain")
    ditch_depth_m: Range = Field((0.5, 1.2), description="m, range of ditch depths")
    ditch_width_m: Range = Field((0.8, 2.0), description="m, range of ditch half-widths (Gaussian sigma)")
    ditch_length_m: Range = Field((30.0, 80.0), description="m, range of ditch lengths")


class VegetationSpec(Section):
    """Trees, bushes, sparse low vegetation and rocks, placed uniformly at random."""

    trees_per_ha: float = Field(250.0, ge=0, description="1/ha, tree density")
    conifer_fraction: float = Field(0.5, ge=0, le=1, description="unitless, share of cone-canopy trees")
    tree_height_m: Range = Field((6.0, 18.0), description="m, range of tree heights")
    trunk_radius_m: Range = Field((0.12, 0.35), description="m, range of trunk radii")
    canopy_radius_m: Range = Field((1.2, 3.5), description="m, range of canopy radii")
    bushes_per_ha: float = Field(300.0, ge=0, description="1/ha, bush density (ellipsoids)")
    bush_radius_m: Range = Field((0.3, 1.0), description="m, range of bush radii")
    sparse_per_ha: float = Field(1500.0, ge=0, description="1/ha, density of sparse low plants (cones)")
    sparse_height_m: Range = Field((0.15, 0.5), description="m, range of sparse-plant heights")
    rocks_per_ha: float = Field(60.0, ge=0, description="1/ha, rock density")
    rock_radius_m: Range = Field((0.2, 0.8), description="m, range of rock radii")
    path_clearance_m: float = Field(
        1.2, ge=0, description="m, no trunk, bush or rock closer than this to an actor's route"
    )


class ActorsSpec(Section):
    """Pedestrians and trolleys walking routes near the robot."""

    persons: int = Field(3, ge=1, description="number of pedestrians (actor 1 is the one the robot follows)")
    trolleys: int = Field(2, ge=0, description="number of trolleys")
    person_size_m: tuple[float, float, float] = Field(
        (0.35, 0.6, 1.75), description="m, pedestrian box length (along heading), width, height"
    )
    trolley_size_m: tuple[float, float, float] = Field(
        (1.2, 0.7, 1.0), description="m, trolley box length (along heading), width, height"
    )
    person_speed_mps: Range = Field((0.6, 1.6), description="m/s, range of pedestrian cruise speeds")
    trolley_speed_mps: Range = Field((0.5, 1.3), description="m/s, range of trolley cruise speeds")
    segment_duration_s: Range = Field((2.0, 6.0), description="s, range of durations at one cruise speed")
    stop_probability: float = Field(0.2, ge=0, lt=1, description="unitless, chance that a segment is a stop")
    stop_duration_s: Range = Field((1.0, 4.0), description="s, range of stop durations")
    ramp_s: float = Field(1.0, gt=0, description="s, time to change from one speed to the next (smooth)")
    route_length_m: float = Field(400.0, gt=10, description="m, length of each actor's route")
    waypoint_spacing_m: float = Field(8.0, gt=0, description="m, spacing of the random route waypoints")
    turn_std_deg: float = Field(30.0, ge=0, description="deg, std of the heading change between waypoints")
    spread_m: Range = Field((3.0, 15.0), description="m, range of the other actors' distance from the route")
    start_stretch_m: float = Field(
        60.0, ge=0, description="m, the other actors start beside this first stretch of actor 1's route"
    )


class RobotSpec(Section):
    """The ground vehicle that follows actor 1 over the terrain."""

    follow_distance_m: float = Field(5.0, gt=0, description="m, arc length kept behind the followed actor")
    base_height_m: float = Field(0.3, ge=0, description="m, base_link above the terrain under the robot")
    footprint_m: tuple[float, float] = Field(
        (1.0, 0.7), description="m, wheelbase length and track width the attitude is fitted over"
    )
    knot_interval_s: float = Field(0.1, gt=0, description="s, spacing of the trajectory spline knots")
    vibration_z_m: float = Field(0.003, ge=0, description="m, amplitude of the vertical vibration")
    vibration_rp_deg: float = Field(0.25, ge=0, description="deg, amplitude of the roll and pitch vibration")
    vibration_hz: Range = Field((2.0, 6.0), description="Hz, range of the vibration frequencies")


# ---------------------------------------------------------------------------------------
# sensors


class ExtrinsicSpec(Section):
    """A sensor's pose on the robot: translation and roll/pitch/yaw (extrinsic x, y, z)."""

    xyz_m: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="m, position in base_link")
    rpy_deg: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="deg, roll pitch yaw of the sensor body in base_link"
    )


class LidarSpec(Section):
    """A spinning multi-beam lidar after the RoboSense RS-Ruby Lite."""

    beams: int = Field(80, ge=1, description="number of lasers (rings), ring 0 is the lowest")
    columns: int = Field(1800, ge=8, description="firings per revolution")
    rate_hz: float = Field(10.0, gt=0, description="Hz, revolutions per second")
    elevation_min_deg: float = Field(-25.0, description="deg, lowest beam")
    elevation_max_deg: float = Field(15.0, description="deg, highest beam")
    horizon_concentration: float = Field(
        0.7, ge=0, lt=1, description="unitless, 0 = even beam spacing, towards 1 = denser near the horizon"
    )
    min_range_m: float = Field(0.5, ge=0, description="m, hits nearer than this are dropped")
    max_range_m: float = Field(150.0, gt=0, description="m, hits farther than this are dropped")
    range_noise_m: float = Field(0.02, ge=0, description="m, std of the Gaussian range noise")
    dropout: float = Field(0.01, ge=0, lt=1, description="unitless, chance that a return is lost")
    intensity_noise: float = Field(0.05, ge=0, description="unitless, relative std of the intensity noise")


class CameraSpec(Section):
    """A global-shutter pinhole camera rendered by ray casting, triggered with the lidar."""

    enabled: bool = Field(True, description="render and record images")
    width: int = Field(640, ge=8, description="px, image width")
    height: int = Field(480, ge=8, description="px, image height")
    fx: float = Field(380.0, gt=0, description="px, focal length along x")
    fy: float = Field(380.0, gt=0, description="px, focal length along y")
    cx: float = Field(319.5, description="px, principal point x")
    cy: float = Field(239.5, description="px, principal point y")
    every_n_sweeps: int = Field(1, ge=1, description="an image at every n-th sweep start (1 = lidar rate)")
    sun_azimuth_deg: float = Field(35.0, description="deg, sun direction azimuth in map (from +x, ccw)")
    sun_elevation_deg: float = Field(50.0, description="deg, sun elevation above the horizon")
    fog_distance_m: float = Field(120.0, gt=0, description="m, distance at which haze reaches 63 %")
    min_visible_pixels: int = Field(10, ge=1, description="px, an actor is visible with at least this many")


class ImuSpec(Section):
    """A MEMS IMU: specific force and angular rate with white noise and bias random walk."""

    rate_hz: float = Field(200.0, gt=0, description="Hz, sample rate")
    gravity_mps2: float = Field(9.80665, gt=0, description="m/s^2, gravity magnitude (along -z of map)")
    noise_free: bool = Field(False, description="write the true signals (no noise, no bias)")
    gyro_noise_density: float = Field(1.7e-4, ge=0, description="rad/s/sqrt(Hz), gyroscope white noise")
    accel_noise_density: float = Field(2.0e-3, ge=0, description="m/s^2/sqrt(Hz), accelerometer white noise")
    gyro_bias_walk: float = Field(2.0e-5, ge=0, description="rad/s^2/sqrt(Hz), gyroscope bias random walk")
    accel_bias_walk: float = Field(3.0e-4, ge=0, description="m/s^3/sqrt(Hz), accelerometer bias random walk")
    gyro_bias_init: float = Field(1.0e-3, ge=0, description="rad/s, std of the gyroscope turn-on bias")
    accel_bias_init: float = Field(2.0e-2, ge=0, description="m/s^2, std of the accelerometer turn-on bias")


class SensorRig(Section):
    """The robot's sensors and where they sit on it."""

    lidar: LidarSpec = Field(default_factory=LidarSpec, description="the spinning lidar")
    camera: CameraSpec = Field(default_factory=CameraSpec, description="the forward camera")
    imu: ImuSpec = Field(default_factory=ImuSpec, description="the IMU")
    lidar_extrinsic: ExtrinsicSpec = Field(default_factory=ExtrinsicSpec, description="base_link -> lidar")
    imu_extrinsic: ExtrinsicSpec = Field(default_factory=ExtrinsicSpec, description="base_link -> imu")
    camera_extrinsic: ExtrinsicSpec = Field(
        default_factory=ExtrinsicSpec,
        description="base_link -> camera body (x forward); the optical frame is rotated from it",
    )


# ---------------------------------------------------------------------------------------
# scenario


class Scenario(Section):
    """One simulated run: world, actors, robot and sensors."""

    name: str = Field("custom", description="scenario name")
    seed: int = Field(0, ge=0, description="random seed of world, motion and sensor noise")
    duration_s: float = Field(10.0, gt=0, le=MAX_DURATION_S, description="s, simulated time")
    start_time_ns: int = Field(
        1_700_000_000_000_000_000, ge=0, description="ns since the epoch, stamp of the first sweep"
    )
    terrain: TerrainSpec = Field(default_factory=TerrainSpec, description="the ground")
    vegetation: VegetationSpec = Field(default_factory=VegetationSpec, description="trees, bushes, rocks")
    actors: ActorsSpec = Field(default_factory=ActorsSpec, description="moving objects")
    robot: RobotSpec = Field(default_factory=RobotSpec, description="the robot's motion")
    sensors: SensorRig = Field(default_factory=SensorRig, description="sensor rig (or the name of one)")

    @model_validator(mode="after")
    def _work_is_bounded(self) -> Scenario:
        for what, (amount, source) in self.work().items():
            if amount > WORK_LIMITS[what]:
                limit = WORK_LIMITS[what]
                raise ValueError(
                    f"{source} ask for {amount:.3g} {what}, more than the {limit:.3g} a run may use"
                )
        return self

    def work(self) -> dict[str, tuple[float, str]]:
        """What the run will hold in memory, by kind: (amount, the fields that set it)."""
        t, v, lidar, camera = self.terrain, self.vegetation, self.sensors.lidar, self.sensors.camera
        area_ha = t.size_m**2 / 1e4
        density = v.trees_per_ha + v.bushes_per_ha + v.sparse_per_ha + v.rocks_per_ha + t.bumps_per_ha
        return {
            "terrain mesh cells": (
                (t.size_m / t.mesh_resolution_m) ** 2,
                "terrain.size_m / mesh_resolution_m",
            ),
            "vegetation objects": (density * area_ha, "vegetation densities (per ha) over terrain.size_m"),
            "lidar points per sweep": (lidar.beams * lidar.columns, "sensors.lidar.beams x columns"),
            "camera pixels": (camera.width * camera.height, "sensors.camera.width x height"),
            "IMU samples": (self.sensors.imu.rate_hz * self.duration_s, "sensors.imu.rate_hz x duration_s"),
            "trajectory spline knots": (
                self.duration_s / self.robot.knot_interval_s,
                "duration_s / robot.knot_interval_s",
            ),
            "actors": (self.actors.persons + self.actors.trolleys, "actors.persons + trolleys"),
            "route waypoints per actor": (
                self.actors.route_length_m / self.actors.waypoint_spacing_m,
                "actors.route_length_m / waypoint_spacing_m",
            ),
        }


def scenario_names() -> list[str]:
    """Names of the scenarios shipped in configs/sim."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def _resolve_sensors(data: dict[str, Any], source: str) -> dict[str, Any]:
    """Replace a rig name (``sensors: ruby_lite``) by the rig file's contents."""
    rig = data.get("sensors")
    if isinstance(rig, str):
        path = SENSOR_DIR / f"{rig}.yaml"
        if not path.is_file():
            known = ", ".join(sorted(p.stem for p in SENSOR_DIR.glob("*.yaml")))
            raise ConfigError(f"{source}: unknown sensor rig {rig!r} (known: {known})")
        data = {**data, "sensors": load_yaml(path)}
    return data


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (sim00..sim07, demo) or a scenario YAML file."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
        if not path.is_file():
            known = ", ".join(scenario_names())
            raise ConfigError(f"unknown scenario {str(name_or_path)!r} (known: {known})")
    data = _resolve_sensors(load_yaml(path), str(path))
    return validate(Scenario, data, str(path))  # type: ignore[return-value]


SCENARIO_HEADER = """rugslam simulator scenario (load with `rugslam sim NAME` or `rugslam sim FILE.yaml`).
Every value carries its unit in the comment above it."""


def scenario_yaml(scenario: Scenario, sensors: str | None = None) -> str:
    """Commented YAML of ``scenario``; with ``sensors`` the rig is written by name."""
    text = to_yaml(scenario, SCENARIO_HEADER)
    if sensors is None:
        return text
    head, _, _ = text.partition("# sensor rig (or the name of one)\nsensors:\n")
    return head + f"# sensor rig (or the name of one): configs/sensors/{sensors}.yaml\nsensors: {sensors}\n"
