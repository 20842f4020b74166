"""ERASOR (Lim, Hwang and Myung, RA-L 2021), written from its paper, as a removal baseline.

Egocentric ratio of pseudo-occupancy-based dynamic object removal, on the run's map (its voxel
centroids): for each query sweep, the map around the sensor (within ``max_range_m``) and the
sweep are divided into the same polar bins (``rings`` x ``sectors``, the paper's region-wise
"Scan Ratio Test"), in its volume of interest (``voi_below_m`` below to ``voi_above_m`` above
the sensor). A bin's pseudo-occupancy is its height span (max z - min z). Where the map
has points and the sweep has some too, a ratio span(sweep) / span(map) below ``ratio`` means
something tall in the map is gone now: the bin's map points are dynamic, except its ground,
which is reverted (the paper's region-wise ground plane fitting, R-GPF): a plane z = a x + b y
+ c is fitted to the sweep's lowest points in the bin (within ``seed_m`` of its lowest), and
map points within ``ground_m`` of that plane are static. Per-point labels of a sweep: the
label of the point's voxel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ErasorSettings:
    max_range_m: float = 80.0
    rings: int = 20
    sectors: int = 60
    ratio: float = 0.2
    min_points: int = 10  # per bin, in both, for the test
    voi_below_m: float = 3.0  # the volume of interest: from this far below the sensor
    voi_above_m: float = 1.5  # to this far above it (canopies overhead are out)
    seed_m: float = 0.5
    ground_m: float = 0.2
    every: int = 2  # query sweeps: every n-th


def _bins(points: np.ndarray, origin: np.ndarray, s: ErasorSettings) -> tuple[np.ndarray, np.ndarray]:
    """Polar bin of each point about ``origin`` (-1 beyond range), and its range."""
    d = points[:, :2] - origin[:2]
    r = np.hypot(d[:, 0], d[:, 1])
    ring = (r / (s.max_range_m / s.rings)).astype(np.int64)
    sector = ((np.arctan2(d[:, 1], d[:, 0]) + np.pi) / (2 * np.pi / s.sectors)).astype(np.int64) % s.sectors
    return np.where(r < s.max_range_m, ring * s.sectors + sector, -1), r


def _span(bins: np.ndarray, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    np.minimum.at(lo, bins, z)
    np.maximum.at(hi, bins, z)
    return lo, hi, np.bincount(bins, minlength=n)


def erasor(
    centroids: np.ndarray, sweeps: list[tuple[np.ndarray, np.ndarray]], s: ErasorSettings | None = None
) -> np.ndarray:
    """Dynamic mask (V,) over map points (V, 3) m, from the sweeps: (points (N, 3) in ``map``,
    T_map_lidar (4, 4)) each."""
    s = s or ErasorSettings()
    centroids = np.asarray(centroids, float)
    n = s.rings * s.sectors
    dynamic = np.zeros(len(centroids), bool)
    for points, T in sweeps[:: s.every]:
        o = T[:3, 3]
        dz = centroids[:, 2] - o[2]
        voi = (dz > -s.voi_below_m) & (dz < s.voi_above_m)
        near = np.flatnonzero(voi & (np.sum((centroids[:, :2] - o[:2]) ** 2, axis=1) < s.max_range_m**2))
        mb, _ = _bins(centroids[near], o, s)
        points = np.asarray(points, float)
        sb, _ = _bins(points, o, s)
        keep_s = (sb >= 0) & (points[:, 2] - o[2] > -s.voi_below_m) & (points[:, 2] - o[2] < s.voi_above_m)
        sp, sb = points[keep_s], sb[keep_s]
        m_lo, m_hi, m_n = _span(mb, centroids[near, 2], n)
        s_lo, s_hi, s_n = _span(sb, sp[:, 2], n)
        test = (m_n >= s.min_points) & (s_n >= s.min_points)
        gone = test & ((s_hi - s_lo) < s.ratio * (m_hi - m_lo))
        if not gone.any():
            continue
        # R-GPF: a plane through each gone bin's lowest sweep points
        seed = gone[sb] & (sp[:, 2] <= s_lo[sb] + s.seed_m)
        b, p = sb[seed], sp[seed]
        A = np.zeros((n, 3, 3))
        y = np.zeros((n, 3))
        cols = (p[:, 0] - o[0], p[:, 1] - o[1], np.ones(len(p)))
        for i in range(3):
            y[:, i] = np.bincount(b, cols[i] * p[:, 2], n)
            for j in range(3):
                A[:, i, j] = np.bincount(b, cols[i] * cols[j], n)
        A += np.eye(3) * 1e-6  # bins with few seeds: a near-flat plane at their mean height
        plane = np.linalg.solve(A[gone], y[gone][..., None])[..., 0]
        coef = np.zeros((n, 3))
        coef[gone] = plane
        in_gone = gone[mb]
        q = centroids[near[in_gone]]
        c = coef[mb[in_gone]]
        ground_z = c[:, 0] * (q[:, 0] - o[0]) + c[:, 1] * (q[:, 1] - o[1]) + c[:, 2]
        dynamic[near[in_gone][np.abs(q[:, 2] - ground_z) > s.ground_m]] = True
    return dynamic
