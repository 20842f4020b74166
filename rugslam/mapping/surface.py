"""The static map's local surface, for the paper's residual test s = r_plane / sqrt(||P||).

Coarse cells (``cell_m``) of the static map keep the count, sum and second moments of the
samples they received (the centroids of the fine map voxels, once each when the voxel is
created). A query point's residual is its distance along the cell's plane normal (the
smallest-eigenvalue eigenvector of the samples' covariance) from the cell's mean, and its
uncertainty ||P|| the variance across the plane (that eigenvalue) plus the sensor's range
variance: s = r / sqrt(lambda_min + sigma^2). A cell with too few samples has no surface:
s = inf (the point is unexplained by the map; only free-space evidence may then remove it).
"""

from __future__ import annotations

import numpy as np

from rugslam.geometry import voxel_keys
from rugslam.mapping.static_map import _grown
from rugslam.mapping.voxel_hash import VoxelHash

_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


class SurfaceCells:
    """Per coarse cell: samples, their sum (3,) and second moments (6,), incrementally."""

    def __init__(self, cell_m: float) -> None:
        self.cell_m = float(cell_m)
        self.index = VoxelHash()
        self._n = np.zeros(0)
        self._s1 = np.zeros((0, 3))
        self._s2 = np.zeros((0, 6))
        # per cell, the plane as last fitted: mean (3), normal (3), variance across it (1);
        # refitted only when the cell has had samples since (most cells a sweep asks about
        # did not change: the eigen-solve would dominate the residual test otherwise)
        self._plane = np.zeros((0, 7))
        self._stale = np.zeros(0, bool)

    def __len__(self) -> int:
        return len(self.index)

    def add(self, samples: np.ndarray) -> None:
        """Add (M, 3) m samples of the static surface."""
        samples = np.asarray(samples, float).reshape(-1, 3)
        if len(samples) == 0:
            return
        keys = voxel_keys(samples, self.cell_m)
        uniq, inv = np.unique(keys, return_inverse=True)
        slots = self.index.lookup(uniq)
        new = slots < 0
        slots[new] = self.index.insert(uniq[new])
        n = self.index.slot_capacity
        self._n, self._s1, self._s2 = _grown(self._n, n), _grown(self._s1, n), _grown(self._s2, n)
        self._plane, self._stale = _grown(self._plane, n), _grown(self._stale, n)
        self._stale[slots] = True
        self._n[slots] += np.bincount(inv, minlength=len(uniq))
        # the sums (3) and second moments (6) of every cell in one bincount over (cell, column):
        # each bin adds its samples in their order, as a bincount per column would
        values = np.empty((len(samples), 9))
        values[:, 0:3] = samples
        for k, (a, b) in enumerate(_PAIRS):
            values[:, 3 + k] = samples[:, a] * samples[:, b]
        bins = (inv[:, None] * 9 + np.arange(9)).ravel()
        moments = np.bincount(bins, values.ravel(), 9 * len(uniq)).reshape(-1, 9)
        self._s1[slots] += moments[:, 0:3]
        self._s2[slots] += moments[:, 3:9]

    def remove_cells(self, keys: np.ndarray) -> None:
        """Forget cells (e.g. under a deleted box); their slots are reused."""
        freed = self.index.delete(keys)
        self._n[freed], self._s1[freed], self._s2[freed] = 0.0, 0.0, 0.0
        self._stale[freed] = True

    def scores(self, q: np.ndarray, sigma_m: float, min_samples: int) -> np.ndarray:
        """s (M,) of points q (M, 3) m against their cells' planes (inf: no surface there)."""
        q = np.asarray(q, float).reshape(-1, 3)
        out = np.full(len(q), np.inf)
        if len(q) == 0 or len(self.index) == 0:
            return out
        keys = voxel_keys(q, self.cell_m)
        uniq, inv = np.unique(keys, return_inverse=True)
        slots = self.index.lookup(uniq)
        ok = slots >= 0
        ok[ok] = self._n[slots[ok]] >= min_samples
        if not ok.any():
            return out
        s = slots[ok]
        self._refit(s[self._stale[s]])
        plane = self._plane[s]
        mu, normal, lam = plane[:, 0:3], plane[:, 3:6], plane[:, 6]
        cell = np.full(len(uniq), -1)
        cell[np.flatnonzero(ok)] = np.arange(len(s))
        c = cell[inv]
        have = c >= 0
        cc = c[have]
        r = np.abs(np.einsum("ij,ij->i", q[have] - mu[cc], normal[cc]))
        out[have] = r / np.sqrt(np.maximum(lam[cc], 0.0) + sigma_m**2)
        return out

    def _refit(self, s: np.ndarray) -> None:
        """Fit the planes of cells ``s`` (distinct slots) from their moments."""
        if len(s) == 0:
            return
        n = np.maximum(self._n[s], 1.0)
        mu = self._s1[s] / n[:, None]
        m2 = self._s2[s] / n[:, None]
        cov = np.empty((len(s), 3, 3))
        for k, (a, b) in enumerate(_PAIRS):
            cov[:, a, b] = cov[:, b, a] = m2[:, k] - mu[:, a] * mu[:, b]
        lam, vec = np.linalg.eigh(cov)  # ascending: column 0 is the normal
        self._plane[s, 0:3] = mu
        self._plane[s, 3:6] = vec[:, :, 0]
        self._plane[s, 6] = lam[:, 0]
        self._stale[s] = False
