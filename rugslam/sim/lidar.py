"""A spinning multi-beam lidar (after the RS-Ruby Lite) with real motion distortion.

All beams of a column fire together; the columns follow each other evenly over one
revolution, starting behind the robot and turning counter-clockwise (about +z of the lidar).
Each column is cast from the lidar's pose at its own time, and each point is written in the
lidar frame at that time, as a real spinning lidar does: the point's ``time`` field says when,
and undoing the motion between columns is the consumer's deskewing. All rays of a sweep go
to the ray caster in one call (each ray carries its own origin); actors are intersected
analytically at each column's own time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.sim.actors import Actors
from rugslam.sim.robot import RobotTrajectory
from rugslam.sim.scenario import LidarSpec
from rugslam.sim.world import World
from rugslam.types import SemanticClass, Sweep

#: Diffuse reflectivity per class (unitless, 0..1): the intensity before the incidence term.
REFLECTIVITY = {
    SemanticClass.TERRAIN: 0.30,
    SemanticClass.TRUNK: 0.45,
    SemanticClass.VEGETATION: 0.60,
    SemanticClass.OTHER_OBJECT: 0.35,
    SemanticClass.PERSON: 0.50,
    SemanticClass.TROLLEY: 0.85,
}
_REFLECTIVITY_LUT = np.zeros(256)
for _cls, _r in REFLECTIVITY.items():
    _REFLECTIVITY_LUT[int(_cls)] = _r


def beam_elevations(spec: LidarSpec) -> np.ndarray:
    """Elevation (rad) of each beam, ascending (ring 0 lowest), denser towards the horizon.

    Beams are even in a warped coordinate w in [0, 1] from the horizon outwards on each side,
    elevation = limit * ((1 - c) w + c w^2): the spacing grows from (1 - c) times the mean at
    the horizon to (1 + c) times it at the edges. The share of beams below the horizon matches
    the share of the field of view below it.
    """
    lo, hi, c = spec.elevation_min_deg, spec.elevation_max_deg, spec.horizon_concentration
    x = np.linspace(0.0, 1.0, spec.beams)
    x0 = -lo / (hi - lo) if lo < 0 < hi else (1.0 if hi <= 0 else 0.0)
    below = x < x0
    w = np.where(below, (x0 - x) / max(x0, 1e-12), (x - x0) / max(1 - x0, 1e-12))
    shape = (1 - c) * w + c * w**2
    return np.radians(np.where(below, lo * shape, hi * shape) if lo < 0 < hi else lo + (hi - lo) * x)


@dataclass
class LidarScan:
    """One simulated sweep with its per-point ground truth (same order as the sweep's points)."""

    sweep: Sweep
    semantic: np.ndarray  # (N,) SemanticClass id of what each point hit
    actor: np.ndarray  # (N,) index of the actor hit, -1 for the static world
    column: np.ndarray  # (N,) column index (the point's time is column / (columns * rate))


class Lidar:
    """Beam pattern, column timing, and the sweep simulation."""

    def __init__(self, spec: LidarSpec, T_base_lidar: np.ndarray):
        self.spec = spec
        self.T_base_lidar = T_base_lidar
        self.elevations = beam_elevations(spec)
        columns = np.arange(spec.columns)
        self.azimuths = np.pi + 2 * np.pi * columns / spec.columns  # start behind, turn ccw
        self.period_s = 1.0 / spec.rate_hz
        self.column_offsets_s = columns * self.period_s / spec.columns
        ce, se = np.cos(self.elevations), np.sin(self.elevations)
        ca, sa = np.cos(self.azimuths), np.sin(self.azimuths)
        self.directions = np.stack(
            [
                ca[:, None] * ce[None, :],
                sa[:, None] * ce[None, :],
                np.broadcast_to(se, (spec.columns, spec.beams)),
            ],
            axis=-1,
        )  # (C, B, 3) unit, lidar frame
        # per-ray tables, ray r = column * beams + beam, built once
        self._column = np.repeat(columns, spec.beams)
        self._ray_time_s = self.column_offsets_s[self._column].astype(np.float32)
        self._ring = np.tile(np.arange(spec.beams, dtype=np.uint16), spec.columns)
        self._directions_flat = self.directions.reshape(-1, 3)

    def scan(
        self,
        world: World,
        actors: Actors,
        robot: RobotTrajectory,
        start_s: float,
        stamp_ns: int,
        rng: np.random.Generator,
    ) -> LidarScan:
        """The sweep that starts at ``start_s`` (s of simulated time), stamped ``stamp_ns``."""
        spec = self.spec
        n_beam = spec.beams
        times = start_s + self.column_offsets_s
        poses = robot.poses(times) @ self.T_base_lidar  # (C, 4, 4) T_map_lidar per column
        dirs_grouped = np.matmul(self.directions, np.swapaxes(poses[:, :3, :3], 1, 2))  # (C, B, 3) in map
        dirs_map = dirs_grouped.reshape(-1, 3)
        origins = np.repeat(poses[:, :3, 3], n_beam, axis=0)

        static = world.cast(origins, dirs_map)
        centres, yaws = actors.boxes(times)
        moving = actors.intersect(poses[:, :3, 3], dirs_grouped, centres, yaws)
        on_actor = moving.distance < static.distance
        distance = np.where(on_actor, moving.distance, static.distance)
        semantic = np.where(on_actor, actors.semantic[moving.index], static.semantic)
        normal = np.where(on_actor[:, None], moving.normal, static.normal)

        # noise draws for every ray (hit or not), so the streams never depend on the scene
        noise = rng.standard_normal(len(distance)) * spec.range_noise_m
        lost = rng.random(len(distance)) < spec.dropout
        speckle = rng.standard_normal(len(distance)) * spec.intensity_noise
        keep = (distance >= spec.min_range_m) & (distance <= spec.max_range_m) & ~lost
        keep &= distance + noise > 0

        cos_incidence = np.abs((normal * dirs_map).sum(axis=1))
        texture = np.where(on_actor, 1.0, 0.85 + 0.3 * static.texture)
        intensity = 255.0 * _REFLECTIVITY_LUT[semantic] * cos_incidence * texture * (1 + speckle)

        idx = np.flatnonzero(keep)
        xyz = self._directions_flat[idx]
        xyz *= (distance[idx] + noise[idx])[:, None]
        sweep = Sweep(
            stamp_ns=stamp_ns,
            xyz=xyz.astype(np.float32).astype(np.float64),  # float32, as the cloud carries it
            time=self._ray_time_s[idx],
            intensity=np.clip(intensity[idx], 0, 255).astype(np.float32),
            ring=self._ring[idx],
            frame_id="lidar",
        )
        actor = np.where(on_actor, moving.index, -1)[idx]
        return LidarScan(sweep, semantic[idx], actor, self._column[idx])
