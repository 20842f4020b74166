"""Free-space evidence from range images: was a place seen empty by another sweep's rays?

As Removert and DUFOMap reason: if a ray of sweep j passed through the place of point q and
ended beyond it, nothing was at q at time j. A point that other sweeps saw through is
dynamic; a point no other ray reached (a tree first coming into view, a wall behind an
occluder) has no such evidence and stays static, so new static structure is never removed.

Each sweep keeps one spherical range image about its sensor origin (azimuth x elevation
bins of ``resolution_deg``), holding the nearest range per pixel. The image is min-filtered
over the 3x3 pixels around (those with returns), so a place counts as seen free only when
the rays around it all went further: at grazing incidence the ground between two beams must
not look free, nor a thin trunk that one sweep's beams happened to miss. Where no ray around
returned (sky, beyond range) nothing is known, and nothing is free.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter


class RangeImage:
    """The nearest return per (elevation, azimuth) pixel of one sweep, about its sensor origin."""

    def __init__(
        self,
        points_map: np.ndarray,
        T_map_lidar: np.ndarray,
        resolution_deg: float = 1.0,
        dilate: bool = True,
    ) -> None:
        """``points_map`` (N, 3) m: the sweep's points (e.g. voxel centroids) in ``map``;
        ``T_map_lidar`` (4, 4): the sensor pose whose origin the rays leave from; ``dilate``:
        the 3x3 minimum (off: each pixel's own nearest return, as Removert compares)."""
        self.res = np.deg2rad(resolution_deg)
        self.cols = int(np.ceil(2 * np.pi / self.res))
        self.rows = int(np.ceil(np.pi / self.res)) + 1
        self.origin = np.asarray(T_map_lidar, float)[:3, 3].copy()
        self.R_lidar_map = np.asarray(T_map_lidar, float)[:3, :3].T.copy()
        pix, rng = self._project(np.asarray(points_map, float))
        flat = np.full(self.rows * self.cols, np.inf, np.float32)
        np.minimum.at(flat, pix, rng.astype(np.float32))
        # 3x3 minimum over the pixels with returns, wrapping around in azimuth; a pixel with no
        # return among its neighbours stays unknown (0: never free)
        image = flat.reshape(self.rows, self.cols)
        if dilate:
            image = minimum_filter(image, size=3, mode=("nearest", "wrap"))
        image[np.isinf(image)] = 0.0
        self.image = image

    def _project(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = (q - self.origin) @ self.R_lidar_map.T
        rng = np.linalg.norm(d, axis=1)
        az = np.arctan2(d[:, 1], d[:, 0])
        el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
        col = ((az + np.pi) / self.res).astype(np.int64) % self.cols
        row = np.clip(((el + np.pi / 2) / self.res).astype(np.int64), 0, self.rows - 1)
        return row * self.cols + col, rng

    def ranges(self, q_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For points (M, 3): this sweep's range at their pixel (0 = unknown) and their own range, m."""
        pix, rng = self._project(np.asarray(q_map, float).reshape(-1, 3))
        return self.image.ravel()[pix], rng

    def seen_free(self, q_map: np.ndarray, margin_m: float, margin_per_m: float = 0.0) -> np.ndarray:
        """Whether this sweep's rays went beyond each point (M, 3) by more than
        ``margin_m + margin_per_m * range`` (m): the place was empty at this sweep's time."""
        if len(q_map) == 0:
            return np.zeros(0, bool)
        pix, rng = self._project(np.asarray(q_map, float))
        return self.image.ravel()[pix] > rng + margin_m + margin_per_m * rng
