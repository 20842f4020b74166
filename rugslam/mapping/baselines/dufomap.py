"""DUFOMap (Duberg et al., RA-L 2024) through its own Python package, as a removal baseline.

DUFOMap is offline: every sweep is integrated into its void map first (``run``), the void
regions are then propagated once (``oncePropagateCluster``), and each sweep's points are
finally labelled against the finished map (``segment``). The package is an optional extra:
``pip install -e '.[baselines]'`` (dufomap, BSD licence). Settings default to its paper's:
0.1 m voxels, d_s = 0.2 m (hits inflated), d_p = 1 (unknown inflated).
"""

from __future__ import annotations

import numpy as np

from rugslam.errors import RugslamError


class Dufomap:
    """Two passes over the sweeps: :meth:`integrate` each, :meth:`finish`, then :meth:`dynamic`."""

    def __init__(self, resolution_m: float = 0.1, d_s: float = 0.2, d_p: int = 1, threads: int = 1) -> None:
        try:
            from dufomap import dufomap
        except ImportError:
            raise RugslamError("DUFOMap is not installed: pip install -e '.[baselines]'") from None
        self._map = dufomap(resolution_m, d_s, d_p, num_threads=threads)
        self._finished = False

    def integrate(self, points_map: np.ndarray, T_map_lidar: np.ndarray) -> None:
        """Add one sweep: points (N, 3) m in ``map``, the sensor pose its rays leave from."""
        self._map.run(
            np.asarray(points_map, np.float32), np.asarray(T_map_lidar, np.float64), cloud_transform=False
        )

    def finish(self) -> None:
        """Propagate the void regions once (DUFOMap's last step before labelling)."""
        self._map.oncePropagateCluster(if_propagate=True, if_cluster=False)
        self._finished = True

    def dynamic(self, points_map: np.ndarray, T_map_lidar: np.ndarray) -> np.ndarray:
        """Per point (N,) bool: inside a void region of the finished map."""
        if not self._finished:
            self.finish()
        pts = np.asarray(points_map, np.float32)
        return self._map.segment(pts, np.asarray(T_map_lidar, np.float64), cloud_transform=False).astype(bool)
