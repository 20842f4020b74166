"""A voxel-hashed local map around the robot, the registration target of the odometry loop.

As KISS-ICP's paper describes: points (in the map frame) are binned into cubic voxels; a voxel
keeps at most ``max_points_per_voxel`` points, the first ones it received (so the map does not
drift towards the newest sweep), and points farther than ``radius_m`` from the robot are
dropped, so the map's size stays bounded however long the run.

Insertion costs what the new points cost, not what the map holds: the points already in the
map are capped and come first, so every one of them stays, and only the new points need
ranking within their voxels (against the count the voxel already holds). Their voxel keys are
kept beside them, so the map is never hashed again; the result is the same array, point for
point and in the same order, as merging and capping everything anew.
"""

from __future__ import annotations

import numpy as np

from rugslam.geometry import voxel_keys


class LocalMap:
    """Points in the map frame, voxel-capped and cropped to a radius around the robot."""

    def __init__(self, voxel_m: float, max_points_per_voxel: int, radius_m: float):
        self.voxel_m = voxel_m
        self.max_points_per_voxel = max_points_per_voxel
        self.radius_m = radius_m
        self._points = np.zeros((0, 3))
        self._keys = np.zeros(0, np.int64)  # voxel_keys of _points, row for row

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
        new_keys = voxel_keys(new, self.voxel_m)
        # old points first: they win a full voxel, so a new point is kept while its rank among
        # the new points of its voxel plus what the voxel already holds is under the cap
        order = np.argsort(new_keys, kind="stable")
        sorted_new = new_keys[order]
        starts = np.flatnonzero(np.r_[True, sorted_new[1:] != sorted_new[:-1]])
        group_start = np.repeat(starts, np.diff(np.r_[starts, len(sorted_new)]))
        held = np.sort(self._keys)
        already = np.searchsorted(held, sorted_new, "right") - np.searchsorted(held, sorted_new, "left")
        keep = np.zeros(len(new), bool)
        keep[order] = (np.arange(len(sorted_new)) - group_start) + already < self.max_points_per_voxel
        merged = np.concatenate([self._points, new[keep]])
        keys = np.concatenate([self._keys, new_keys[keep]])
        near = np.sum((merged - np.asarray(robot_position)[:3]) ** 2, axis=1) <= self.radius_m**2
        self._points, self._keys = merged[near], keys[near]
