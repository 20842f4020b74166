"""A voxel-hashed local map around the robot, the registration target of the odometry loop.

As KISS-ICP's paper describes: points (in the map frame) are binned into cubic voxels; a voxel
keeps at most ``max_points_per_voxel`` points, the first ones it received (so the map does not
drift towards the newest sweep), and points farther than ``radius_m`` from the robot are
dropped, so the map's size stays bounded however long the run.
"""

from __future__ import annotations

import numpy as np

from rugslam.geometry import first_per_voxel, voxel_keys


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
