"""A voxel-hashed local map around the robot, the registration target of the odometry loop.

As KISS-ICP's paper describes: points (in the map frame) are binned into cubic voxels; a voxel
keeps at most ``max_points_per_voxel`` points, the first ones it received (so the map does not
drift towards the newest sweep), and points farther than ``radius_m`` from the robot are
dropped, so the map's size stays bounded however long the run.
"""

from __future__ import annotations

import numpy as np

_BITS = 21  # per axis: +-2^20 voxels, e.g. +-524 km at 0.5 m
_OFFSET = 1 << (_BITS - 1)


def voxel_keys(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One int64 hash per point: its voxel's integer coordinates packed 21 bits an axis."""
    ijk = np.floor(points / voxel_m).astype(np.int64) + _OFFSET
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


def first_per_voxel(keys: np.ndarray, limit: int) -> np.ndarray:
    """Boolean mask keeping, in each voxel, the first ``limit`` points in input order."""
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
    group_start = np.repeat(starts, np.diff(np.r_[starts, len(keys)]))
    keep = np.zeros(len(keys), bool)
    keep[order] = (np.arange(len(keys)) - group_start) < limit
    return keep


class LocalMap:
    """Points in the map frame, voxel-capped and cropped to a radius around the robot."""

    def __init__(self, voxel_m: float, max_points_per_voxel: int, radius_m: float):
        self.voxel_m = voxel_m
        self.max_points_per_voxel = max_points_per_voxel
        self.radius_m = radius_m
        self._points = np.zeros((0, 3))

    def __len__(self) -> int:
        return int(self._points.shape[0])

    @property
    def points(self) -> np.ndarray:
        """(N, 3) map-frame points, metres (a read-only view)."""
        view = self._points.view()
        view.flags.writeable = False
        return view

    def add(self, points_map: np.ndarray, robot_position: np.ndarray) -> None:
        """Insert map-frame points, then drop what is beyond ``radius_m`` of ``robot_position``."""
        new = np.asarray(points_map, dtype=np.float64)[:, :3]
        new = new[np.all(np.isfinite(new), axis=1)]
        merged = np.concatenate([self._points, new])  # old points first: they win a full voxel
        merged = merged[first_per_voxel(voxel_keys(merged, self.voxel_m), self.max_points_per_voxel)]
        near = np.sum((merged - np.asarray(robot_position)[:3]) ** 2, axis=1) <= self.radius_m**2
        self._points = merged[near]
