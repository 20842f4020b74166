"""A voxel grid that accumulates map points and keeps one point per voxel: their centroid.

Used to downsample the registered points of a whole run into the exported map: however many
sweeps see a surface, it is represented once per ``voxel_m`` cube, at the mean of the points
that fell in it (less noisy than any single return).

``VoxelMap`` is the incremental :class:`rugslam.mapping.static_map.StaticMap` (a voxel hash,
O(points added) per ``add``); the name stays for the callers that use ``add``, ``points`` and
``len()``.
"""

from __future__ import annotations

from rugslam.mapping.static_map import StaticMap

VoxelMap = StaticMap

__all__ = ["VoxelMap"]
