"""Keyframes: the sweeps that become states of the factor graph, as LIO-SAM selects them.

A sweep becomes a keyframe when the lidar has moved ``distance_m`` or turned ``angle_rad`` since
the last keyframe (LIO-SAM: 1 m / 0.2 rad), or when ``max_interval_s`` has passed, so that IMU
preintegration between two states never runs long enough for the bias to make it drift (a
robot standing still would otherwise never make one). Each keyframe keeps its deskewed points
in its own lidar frame, at the registration resolution only: the local map and loop-closure
submaps are rebuilt from them with the latest optimised poses. Keyframes are kept for the whole
run (every one may close a loop), so what each holds is what the run's memory grows by; the
exported maps are the static mapper's, not drawn from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from rugslam.config import SlamConfig, default
from rugslam.geometry import first_per_voxel, rotation_angle, transform_points, voxel_keys
from rugslam.types import NS_PER_S


@dataclass(frozen=True)
class KeyframePolicy:
    """When a sweep becomes a keyframe; units in the names."""

    distance_m: float = default(SlamConfig, "keyframe_distance_m")
    angle_rad: float = default(SlamConfig, "keyframe_angle_rad")
    max_interval_s: float = default(SlamConfig, "keyframe_max_interval_s")

    def is_keyframe(self, T_map_last: np.ndarray, T_map_now: np.ndarray, elapsed_ns: int) -> bool:
        """True when ``T_map_now`` is far enough (or long enough) from the last keyframe."""
        T = np.linalg.inv(T_map_last) @ T_map_now
        return (
            float(np.linalg.norm(T[:3, 3])) >= self.distance_m
            or rotation_angle(T[:3, :3]) >= self.angle_rad
            or elapsed_ns >= self.max_interval_s * NS_PER_S
        )


@dataclass
class Keyframe:
    """One graph state: its sweep's stamp, its (latest optimised) pose and its points."""

    index: int  # graph index: X(index), V(index), B(index)
    stamp_ns: int
    T_map_lidar: np.ndarray  # (4, 4), updated after every optimisation
    points: np.ndarray  # (N, 3) float32, deskewed, lidar frame, registration resolution

    @property
    def position(self) -> np.ndarray:
        return self.T_map_lidar[:3, 3]

    def points_in_map(self) -> np.ndarray:
        """(N, 3) float64 registration-resolution points in the map frame."""
        return transform_points(self.T_map_lidar, self.points)


class Keyframes:
    """The keyframes of a run, in order, with radius search over their positions."""

    def __init__(self) -> None:
        self._items: list[Keyframe] = []

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, i: int) -> Keyframe:
        return self._items[i]

    def __iter__(self):
        return iter(self._items)

    def append(self, keyframe: Keyframe) -> None:
        self._items.append(keyframe)

    @property
    def last(self) -> Keyframe:
        return self._items[-1]

    def positions(self) -> np.ndarray:
        """(K, 3) m, keyframe positions in the map."""
        return np.array([k.position for k in self._items]).reshape(-1, 3)

    def within(self, position: np.ndarray, radius_m: float) -> list[int]:
        """Indices of the keyframes within ``radius_m`` of ``position``, nearest first."""
        if not self._items:
            return []
        positions = self.positions()
        tree = cKDTree(positions)
        found = tree.query_ball_point(np.asarray(position, dtype=np.float64), radius_m)
        return sorted(found, key=lambda i: float(np.linalg.norm(positions[i] - position)))

    def newest_per_cell(self, indices: list[int], cell_m: float, per_cell: int) -> list[int]:
        """The newest ``per_cell`` of ``indices`` in each cube of ``cell_m`` (m) of keyframe
        positions, oldest first: keyframes bounded by the area they cover, not by how often
        the robot came by (``cell_m`` 0: all of them)."""
        ordered = sorted(indices)
        if cell_m <= 0 or not ordered:
            return ordered
        keys = voxel_keys(np.array([self._items[i].position for i in ordered]), cell_m)
        newest = first_per_voxel(keys[::-1], per_cell)[::-1]
        return [i for i, keep in zip(ordered, newest.tolist(), strict=True) if keep]

    def submap(self, indices: list[int]) -> np.ndarray:
        """(N, 3) map-frame points of the given keyframes, stacked."""
        if not indices:
            return np.zeros((0, 3))
        return np.concatenate([self._items[i].points_in_map() for i in indices])
