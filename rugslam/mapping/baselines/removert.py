"""Removert (Kim and Kim, IROS 2020: "Remove, then Revert"), written from its paper, as a baseline.

Offline, on the whole run's map (here its voxel centroids at the export voxel):
- remove: for each sweep, the map points within its range are projected into the sweep's
  range image (nearest return per pixel, at each resolution of ``remove_resolutions_deg``,
  finest first); a map point whose range is shorter than the sweep's range at its pixel by
  more than ``threshold_m + threshold_per_m * range`` was seen through by that sweep and gets
  a vote; ``min_votes`` votes make it dynamic;
- revert: from every ``revert_every``-th sweep's viewpoint, the points kept so far (the static
  map) make a range image at the coarser ``revert_resolution_deg``; a removed point whose
  range agrees with it (within ``revert_m + revert_per_m * range``) lies on a static surface
  and is static again (the coarse pixel forgives fine pixels' misalignment: ground under a
  removed object).
Per-point labels of a sweep: the label of the point's voxel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.mapping.visibility import RangeImage


@dataclass
class RemovertSettings:
    remove_resolutions_deg: tuple[float, ...] = (0.5, 1.0)
    revert_resolution_deg: float = 2.0
    threshold_m: float = 0.5
    threshold_per_m: float = 0.05
    min_votes: int = 2
    revert_m: float = 0.3
    revert_per_m: float = 0.05
    revert_every: int = 5
    max_range_m: float = 60.0


def removert(
    centroids: np.ndarray, sweeps: list[tuple[np.ndarray, np.ndarray]], s: RemovertSettings | None = None
) -> np.ndarray:
    """Dynamic mask (V,) over map points (V, 3) m, from the sweeps: (points (N, 3) in ``map``,
    T_map_lidar (4, 4)) each."""
    s = s or RemovertSettings()
    centroids = np.asarray(centroids, float)
    votes = np.zeros(len(centroids), np.int64)
    for points, T in sweeps:
        near = np.flatnonzero(np.sum((centroids - T[:3, 3]) ** 2, axis=1) <= s.max_range_m**2)
        for res in s.remove_resolutions_deg:
            scan, rng = RangeImage(points, T, res, dilate=False).ranges(centroids[near])
            votes[near] += (scan > 0) & (rng < scan - s.threshold_m - s.threshold_per_m * rng)
    dynamic = votes >= s.min_votes
    back = np.zeros(len(centroids), bool)
    for _, T in sweeps[:: s.revert_every]:
        d2 = np.sum((centroids - T[:3, 3]) ** 2, axis=1) <= s.max_range_m**2
        kept, removed = np.flatnonzero(d2 & ~dynamic), np.flatnonzero(d2 & dynamic)
        if len(kept) == 0 or len(removed) == 0:
            continue
        image = RangeImage(centroids[kept], T, s.revert_resolution_deg, dilate=False)
        scan, rng = image.ranges(centroids[removed])
        back[removed[(scan > 0) & (np.abs(rng - scan) <= s.revert_m + s.revert_per_m * rng)]] = True
    return dynamic & ~back
