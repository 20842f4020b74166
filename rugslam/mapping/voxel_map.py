"""A voxel grid that accumulates map points and keeps one point per voxel: their centroid.

Used to downsample the registered points of a whole run into the exported map: however many
sweeps see a surface, it is represented once per ``voxel_m`` cube, at the mean of the points
that fell in it (less noisy than any single return).
"""

from __future__ import annotations

import numpy as np

from rugslam.slam.localmap import voxel_keys


class VoxelMap:
    """Point sums and counts per voxel; ``points`` are the centroids."""

    def __init__(self, voxel_m: float):
        if voxel_m <= 0:
            raise ValueError(f"voxel size must be positive, got {voxel_m} m")
        self.voxel_m = voxel_m
        self._keys = np.zeros(0, np.int64)
        self._sums = np.zeros((0, 3))
        self._counts = np.zeros(0, np.int64)

    def __len__(self) -> int:
        return int(self._keys.shape[0])

    def add(self, points: np.ndarray) -> None:
        """Insert (N, 3) map-frame points (non-finite ones are skipped)."""
        points = np.asarray(points, dtype=np.float64)[:, :3]
        points = points[np.all(np.isfinite(points), axis=1)]
        if len(points) == 0:
            return
        keys = np.concatenate([self._keys, voxel_keys(points, self.voxel_m)])
        sums = np.concatenate([self._sums, points])
        counts = np.concatenate([self._counts, np.ones(len(points), np.int64)])
        self._keys, inverse = np.unique(keys, return_inverse=True)
        self._sums = np.stack([np.bincount(inverse, sums[:, a], len(self._keys)) for a in range(3)], axis=1)
        self._counts = np.bincount(inverse, counts, len(self._keys)).astype(np.int64)

    @property
    def points(self) -> np.ndarray:
        """(M, 3) m, one centroid per occupied voxel."""
        return self._sums / self._counts[:, None]
