"""Build everything a scenario describes: terrain, actors, robot, world, sensors.

Each part draws from its own random stream (spawned from the seed), so changing, say, the
lidar noise leaves the world as it was. The world depends on the scenario alone, not on how
long a particular run lasts: ``record(..., duration_s=...)`` simulates a prefix of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.errors import ConfigError
from rugslam.sim.actors import Actor, Actors
from rugslam.sim.appearance import actor_colours
from rugslam.sim.camera import Camera
from rugslam.sim.lidar import Lidar
from rugslam.sim.paths import Route, random_profile, random_route
from rugslam.sim.rig import Rig
from rugslam.sim.robot import RobotTrajectory, follow
from rugslam.sim.scenario import ActorsSpec, Scenario
from rugslam.sim.terrain import Terrain
from rugslam.sim.world import World
from rugslam.types import NS_PER_S, SemanticClass

#: Random stream of each part (index into the seed's spawned sequences).
#: New parts go at the end, so the existing parts keep their streams.
STREAMS = ("terrain", "routes", "vegetation", "robot", "lidar", "imu", "appearance")


def stream(seed: int, name: str, *extra: int) -> np.random.Generator:
    """The random generator of part ``name`` (and e.g. a sweep index) for ``seed``."""
    return np.random.default_rng([seed, STREAMS.index(name), *extra])


@dataclass
class Simulation:
    """A scenario made concrete."""

    scenario: Scenario
    terrain: Terrain
    actors: Actors
    robot: RobotTrajectory
    world: World
    rig: Rig
    lidar: Lidar
    camera: Camera
    duration_s: float

    @property
    def n_sweeps(self) -> int:
        """Sweeps in the run: every sweep starts before the end and is complete."""
        return int(np.floor(self.duration_s * self.scenario.sensors.lidar.rate_hz + 1e-9))

    def sweep_start_s(self, k: int) -> float:
        """Simulated time (s) at which sweep k starts."""
        return k / self.scenario.sensors.lidar.rate_hz

    def stamp_ns(self, t_s: float | np.ndarray) -> int | np.ndarray:
        """Bag stamp (ns since the epoch) of simulated time t_s (s)."""
        offset = np.round(np.asarray(t_s, dtype=np.float64) * NS_PER_S).astype(np.int64)
        stamp = self.scenario.start_time_ns + offset
        return int(stamp) if np.ndim(stamp) == 0 else stamp

    def imu_times_s(self) -> np.ndarray:
        """Times (s) of the IMU samples: from 0 to the end of the last sweep, inclusive."""
        rate = self.scenario.sensors.imu.rate_hz
        end = self.n_sweeps / self.scenario.sensors.lidar.rate_hz
        return np.arange(int(np.floor(end * rate + 1e-9)) + 1) / rate


def build(scenario: Scenario, duration_s: float | None = None) -> Simulation:
    """The simulation of ``scenario`` for ``duration_s`` (default: the scenario's)."""
    duration = scenario.duration_s if duration_s is None else float(duration_s)
    if duration <= 0:
        raise ConfigError(f"duration must be positive, got {duration} s")
    seed = scenario.seed
    terrain = Terrain(scenario.terrain, stream(seed, "terrain"))
    actors = _actors(scenario, terrain, stream(seed, "routes"), horizon_s=max(duration, scenario.duration_s))
    keep_out = np.concatenate([a.route.samples(0.5) for a in actors.actors])
    world = World(terrain, scenario.vegetation, stream(seed, "vegetation"), keep_out)
    robot = follow(actors.actors[0], terrain, scenario.robot, duration, stream(seed, "robot"))
    rig = Rig.from_spec(scenario.sensors)
    colours = actor_colours(actors.actors, stream(seed, "appearance"))  # the camera's alone
    return Simulation(
        scenario=scenario,
        terrain=terrain,
        actors=actors,
        robot=robot,
        world=world,
        rig=rig,
        lidar=Lidar(scenario.sensors.lidar, rig.T_base_lidar),
        camera=Camera(scenario.sensors.camera, rig.T_base_camera, colours),
        duration_s=duration,
    )


def _actors(scenario: Scenario, terrain: Terrain, rng: np.random.Generator, horizon_s: float) -> Actors:
    """Actor 1 (a pedestrian) leads the robot; the others walk routes that wander near its route.

    Each actor's route and speed come from its own generator spawned from ``rng``, drawn in a
    fixed order, so the routes never depend on ``horizon_s``: only how far the profiles reach.
    """
    spec: ActorsSpec = scenario.actors
    kinds = [SemanticClass.PERSON] * spec.persons + [SemanticClass.TROLLEY] * spec.trolleys
    gens = rng.spawn(len(kinds))
    half = terrain.half_size_m
    turn = np.radians(spec.turn_std_deg)
    lead_rng = gens[0]
    start = lead_rng.uniform(-0.3 * half, 0.3 * half, 2)
    leader_route = random_route(
        lead_rng,
        start,
        lead_rng.uniform(0, 2 * np.pi),
        spec.route_length_m,
        spec.waypoint_spacing_m,
        turn,
        half,
    )
    stretch = min(leader_route.length_m, spec.start_stretch_m)
    actors: list[Actor] = []
    for i, (kind, g) in enumerate(zip(kinds, gens, strict=True)):
        speeds = spec.person_speed_mps if kind == SemanticClass.PERSON else spec.trolley_speed_mps
        if i == 0:
            route: Route = leader_route
            start_m = scenario.robot.follow_distance_m
        else:
            side = g.uniform(*spec.spread_m) * g.choice([-1.0, 1.0])
            s0 = g.uniform(0.0, stretch)
            normal_dir = leader_route.heading(np.array([s0]))[0] + np.pi / 2
            p0 = leader_route.point(np.array([s0]))[0] + side * np.array(
                [np.cos(normal_dir), np.sin(normal_dir)]
            )
            route = random_route(
                g, p0, g.uniform(0, 2 * np.pi), spec.route_length_m, spec.waypoint_spacing_m, turn, half,
                anchor=leader_route, spread_m=spec.spread_m,
            )  # fmt: skip
            start_m = 0.0
        profile = random_profile(
            g,
            horizon_s + 2.0,
            speeds,
            spec.segment_duration_s,
            spec.stop_probability,
            spec.stop_duration_s,
            spec.ramp_s,
        )
        actor = Actor(i + 1, kind, np.array(_size(spec, kind)), route, profile, start_m)
        if actor.start_distance_m + profile.distance(np.array([horizon_s + 1.0]))[0] >= route.length_m:
            raise ConfigError(
                f"actors.route_length_m ({spec.route_length_m} m) is too short for {horizon_s} s: "
                f"actor {i + 1} would reach its route's end"
            )
        actors.append(actor)
    return Actors(actors, terrain)


def _size(spec: ActorsSpec, kind: SemanticClass) -> tuple[float, float, float]:
    return spec.person_size_m if kind == SemanticClass.PERSON else spec.trolley_size_m
