"""The odometry's registration target kept incrementally: a Gaussian voxel map (VGICP).

Rebuilding a GICP target per keyframe means re-estimating a covariance for every point of the
local map (a k-nearest-neighbour search and a 3x3 fit each) and a new k-d tree, growing with
the map (on sim00's first 40 s, a fifth of the odometry's time, and registration against the
tree most of the rest). small_gicp's ``GaussianVoxelMap`` instead accumulates, per voxel
(``vgicp_voxel_m``, the local map's 0.5 m), the mean of the points and of their covariances
(Koide et al., "Voxelized GICP", ICRA 2021), and takes new points by insertion: a keyframe costs
the covariances of its own cloud only (one sweep at 0.25 m) and its insertion. VGICP matches
each source point to the Gaussian of the voxel it falls in, a hash look-up instead of a tree
search, so registration is faster too.

The map is bounded as KISS-ICP bounds its voxel hash, by recency: a voxel that none of the last
``horizon`` keyframes put a point in is dropped (small_gicp's LRU), so its size follows the area
seen lately, not the run's length. When the graph moves the keyframes (a loop closure, gravity
refined), the odometry builds a new one from the keyframes near the robot at their new poses.

Verification (:func:`rugslam.slam.verification.aligned_fraction`) needs the map's local surface:
:attr:`tree` is a k-d tree over the voxel means (one per 0.5 m voxel, a few times fewer points
than the map itself, so it is cheap to rebuild per keyframe) and :attr:`xyz` their positions.
"""

from __future__ import annotations

from collections import OrderedDict, deque

import numpy as np
import small_gicp

from rugslam.geometry import transform_points
from rugslam.slam.registration import RegistrationError, RegistrationSettings


class CloudCache:
    """The newest ``size`` keyframes' clouds with their covariances, by keyframe index.

    A keyframe's covariances are estimated in its own frame, so when the graph moves it only
    its pose changes: a rebuild of the voxel map re-inserts the cached cloud at the new pose
    instead of estimating them again (a k-nearest-neighbour search and a fit per point, most of
    a rebuild's cost). Bounded, so its memory does not grow with the run.
    """

    def __init__(self, size: int):
        self.size = max(int(size), 1)
        self._items: OrderedDict[int, small_gicp.PointCloud] = OrderedDict()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: int) -> small_gicp.PointCloud | None:
        return self._items.get(key)

    def put(self, key: int, cloud: small_gicp.PointCloud) -> None:
        self._items[key] = cloud
        self._items.move_to_end(key)
        while len(self._items) > self.size:
            self._items.popitem(last=False)


class VoxelTarget:
    """A VGICP registration target that grows by :meth:`insert` (duck-types
    :class:`rugslam.slam.registration.Target`: ``settings``, ``voxels``, ``tree``, ``xyz``,
    ``len``)."""

    def __init__(
        self, settings: RegistrationSettings, horizon: int, context: int = 0, cache: CloudCache | None = None
    ):
        if settings.method != "vgicp":
            raise RegistrationError(f"a voxel target registers with vgicp, not {settings.method}")
        self.settings = settings
        self.voxels = small_gicp.GaussianVoxelMap(settings.vgicp_voxel_m)
        # insertions (keyframes) a voxel survives without a new point; checked at every insertion
        self.voxels.set_lru(horizon=max(int(horizon), 1), clear_cycle=1)
        self.tree: small_gicp.KdTree | None = None
        self._xyz = np.zeros((0, 3))
        self._cloud: small_gicp.PointCloud | None = None  # the tree's points, kept alive with it
        # the last `context` insertions' points (map frame): a new keyframe's covariances are
        # estimated together with them (see insert)
        self._context: deque[np.ndarray] = deque(maxlen=max(int(context), 0))
        # keyframes' clouds with covariances, shared with the next voxel map (a rebuild); not
        # with context keyframes: there the covariances depend on the neighbours inserted before
        self._cache = cache if not self._context.maxlen else None

    def __len__(self) -> int:
        """Voxels in the map."""
        return len(self._xyz)

    @property
    def xyz(self) -> np.ndarray:
        """(V, 3) m, map frame: the voxel means (what :attr:`tree` indexes)."""
        return self._xyz

    def insert(
        self, points_lidar: np.ndarray, T_map_lidar: np.ndarray, refresh: bool = True, key: int | None = None
    ) -> None:
        """Add a keyframe's points (lidar frame, (N, 3) m, already downsampled) at its pose.

        Their covariances come from their own neighbourhoods in the cloud (``neighbors``
        points). ``refresh=False`` defers the verification tree (several keyframes in a row:
        call :meth:`refresh` after the last). ``key`` (the keyframe's index) looks the cloud
        and its covariances up in the cache first, and keeps them there.
        """
        cached = self._cache.get(key) if self._cache is not None and key is not None else None
        if cached is not None:  # the same points as before: the same covariances, at the new pose
            self.voxels.insert(cached, np.asarray(T_map_lidar, dtype=np.float64))
            if refresh:
                self.refresh()
            return
        points = np.ascontiguousarray(np.asarray(points_lidar, dtype=np.float64)[:, :3])
        points = points[np.all(np.isfinite(points), axis=1)]
        T = np.asarray(T_map_lidar, dtype=np.float64)
        if self._context.maxlen:
            # one sweep samples far surfaces in rings a metre apart, so the neighbours of a far
            # point lie along its ring and its covariance's plane is a guess; estimated together
            # with the previous keyframes' points, the surface is sampled from several places,
            # as the GICP target's merged map samples it. Those points go in again with the new
            # ones: every keyframe is inserted context + 1 times, so the voxel means keep
            # weighting the keyframes alike.
            here = transform_points(T, points)
            points = np.concatenate([here, *self._context])
            self._context.append(here)
            T = np.eye(4)
        if len(points) >= self.settings.neighbors:
            cloud = small_gicp.PointCloud(points)
            tree = small_gicp.KdTree(cloud, num_threads=self.settings.num_threads)
            small_gicp.estimate_covariances(cloud, tree, self.settings.neighbors, self.settings.num_threads)
            self.voxels.insert(cloud, T)
            if self._cache is not None and key is not None:
                self._cache.put(key, cloud)
        if refresh:
            self.refresh()

    def refresh(self) -> None:
        """Rebuild the verification tree over the current voxel means."""
        means = np.asarray(self.voxels.voxel_points(), dtype=np.float64)
        self._xyz = np.ascontiguousarray(means[:, :3]) if len(means) else np.zeros((0, 3))
        if len(self._xyz):
            self._cloud = small_gicp.PointCloud(self._xyz)
            self.tree = small_gicp.KdTree(self._cloud, num_threads=self.settings.num_threads)
        else:
            self._cloud = self.tree = None
