"""Clusters of the points that stand on the ground, their oriented boxes and geometric features.

Points between ``min_height_m`` and ``max_height_m`` above the local ground (canopies and
low plants left out) go into voxels whose vertical index counts from the ground, so a
cluster follows the terrain. Voxels that touch (26-neighbourhood) form one cluster:
connected components of the sparse voxel graph (``scipy.sparse.csgraph``), found with
``searchsorted`` over sorted voxel keys; no Python loop over points or clusters anywhere.

Boxes: the yaw minimises the footprint area of the rectangle aligned with it (a coarse
search over [0, 90) deg, then a fine one around the best), evaluated for all clusters at
once with ``reduceat`` over the points sorted by cluster; length is the longer side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from rugslam.geometry import voxel_keys

#: Forward half of the 26-neighbourhood (the other half is the same edges reversed), as
#: differences of packed voxel keys (rugslam.geometry.voxel_keys packs i, j, k into one int64).
_OFFSETS = np.array(
    [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) > (0, 0, 0)]
)
_NEIGHBOUR_DELTAS = voxel_keys(_OFFSETS + 0.5, 1.0) - voxel_keys(np.full((1, 3), 0.5), 1.0)
#: Yaw search: coarse steps over [0, 90) deg, then fine steps within half a coarse step of the best.
COARSE_YAW_DEG = 10.0
FINE_YAW_DEG = 1.0
#: Height bins of the per-cluster histogram feature.
HEIGHT_BINS = 10
#: Bands of the cluster's own height for the outline features (lower, middle, upper third).
BANDS = 3


@dataclass
class Clusters:
    """Clusters of one sweep: per-point labels and per-cluster boxes (sensor frame)."""

    labels: np.ndarray  # (M,) int64 cluster of each input point, -1 = none (too small)
    boxes: np.ndarray  # (C, 7) x, y, z, yaw, l, w, h (m, rad), tracking's box layout
    counts: np.ndarray  # (C,) points per cluster
    ground_z: np.ndarray  # (C,) m, ground surface height under the cluster (median of z - height)

    def __len__(self) -> int:
        return int(self.counts.shape[0])


def voxel_components(xyh: np.ndarray, voxel_m: float) -> np.ndarray:
    """Connected component (26-neighbourhood of ``voxel_m`` voxels) of each point (M, 3) -> (M,) int64."""
    if len(xyh) == 0:
        return np.zeros(0, np.int64)
    keys, inverse = np.unique(voxel_keys(xyh, voxel_m), return_inverse=True)
    rows, cols = [], []
    for delta in _NEIGHBOUR_DELTAS:  # a neighbour's key is the key plus its packed offset
        nb = keys + delta
        pos = np.minimum(np.searchsorted(keys, nb), len(keys) - 1)
        hit = keys[pos] == nb
        rows.append(np.flatnonzero(hit))
        cols.append(pos[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(len(keys), len(keys)))
    _, comp = connected_components(graph, directed=False)
    return comp[inverse].astype(np.int64)


def _segment_extent(u: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.minimum.reduceat(u, starts), np.maximum.reduceat(u, starts)


def fit_boxes(xyz: np.ndarray, starts: np.ndarray, ground_z: np.ndarray) -> np.ndarray:
    """(C, 7) boxes of points sorted by cluster (cluster c = xyz[starts[c]:starts[c+1]]).

    The footprint is the min-area rectangle over a yaw search; the box spans from the ground
    surface under the cluster (``ground_z``, m) to its highest point.
    """
    x, y = xyz[:, 0], xyz[:, 1]
    sizes = np.diff(np.append(starts, len(xyz)))

    def extents(yaw: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per cluster, the point extents along yaw (C,) rad and across it."""
        ca, sa = np.repeat(np.cos(yaw), sizes), np.repeat(np.sin(yaw), sizes)
        return (*_segment_extent(x * ca + y * sa, starts), *_segment_extent(y * ca - x * sa, starts))

    def best_of(candidates: np.ndarray) -> np.ndarray:
        """The yaw of least footprint area among candidates (C, K) rad."""
        area = np.empty(candidates.shape)
        for k in range(candidates.shape[1]):
            lo_u, hi_u, lo_w, hi_w = extents(candidates[:, k])
            area[:, k] = (hi_u - lo_u) * (hi_w - lo_w)
        return candidates[np.arange(len(starts)), np.argmin(area, axis=1)]

    coarse = np.radians(np.arange(0.0, 90.0, COARSE_YAW_DEG))
    yaw = best_of(np.broadcast_to(coarse, (len(starts), len(coarse))))
    fine = np.radians(np.arange(-COARSE_YAW_DEG / 2, COARSE_YAW_DEG / 2 + 1e-9, FINE_YAW_DEG))
    yaw = best_of(yaw[:, None] + fine[None, :])

    lo_u, hi_u, lo_w, hi_w = extents(yaw)
    top = np.maximum.reduceat(xyz[:, 2], starts)
    mu, mw = (lo_u + hi_u) / 2, (lo_w + hi_w) / 2
    cy, sy = np.cos(yaw), np.sin(yaw)
    cx_, cy_ = mu * cy - mw * sy, mu * sy + mw * cy
    length, width = hi_u - lo_u, hi_w - lo_w
    # length along the heading is the longer side: turn the frame by 90 deg where it is not
    swap = width > length
    yaw = np.where(swap, yaw + np.pi / 2, yaw)
    length, width = np.where(swap, width, length), np.where(swap, length, width)
    height = np.maximum(top - ground_z, 0.05)
    yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2  # a box is symmetric: yaw in [-pi/2, pi/2)
    return np.column_stack([cx_, cy_, ground_z + height / 2, yaw, length, width, height])


def cluster_points(
    xyz: np.ndarray, height: np.ndarray, voxel_m: float, min_points: int
) -> tuple[Clusters, np.ndarray]:
    """Cluster points (M, 3) with heights above ground (M,); also return the sort order by cluster.

    Clusters with fewer than ``min_points`` points are dropped (label -1). ``order`` lists the
    kept points sorted by cluster, so ``xyz[order]`` is contiguous per cluster.
    """
    comp = voxel_components(np.column_stack([xyz[:, :2], height]), voxel_m)
    counts = np.bincount(comp) if len(comp) else np.zeros(0, np.int64)
    big = np.flatnonzero(counts >= min_points)
    relabel = np.full(len(counts), -1, np.int64)
    relabel[big] = np.arange(len(big))
    labels = relabel[comp] if len(comp) else comp
    order = np.flatnonzero(labels >= 0)
    order = order[np.argsort(labels[order], kind="stable")]
    return clusters_of(xyz, height, labels, order, counts[big]), order


def clusters_of(
    xyz: np.ndarray, height: np.ndarray, labels: np.ndarray, order: np.ndarray, counts: np.ndarray
) -> Clusters:
    """The Clusters (boxes, ground heights) of points ``xyz[order]`` taken in runs of ``counts``."""
    counts = np.asarray(counts, np.int64)
    if len(counts) == 0:
        return Clusters(labels, np.zeros((0, 7)), counts, np.zeros(0))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    sorted_xyz = xyz[order]
    base = sorted_xyz[:, 2] - height[order]
    # median ground under the cluster, robust to a few points over a ditch edge
    ground_z = _segment_median(base, starts, counts)
    boxes = fit_boxes(sorted_xyz, starts, ground_z)
    return Clusters(labels, boxes, counts, ground_z)


def _segment_median(values: np.ndarray, starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Median of each contiguous segment (one lexsort for all of them)."""
    seg = np.repeat(np.arange(len(starts)), counts)
    idx = np.lexsort((values, seg))
    return values[idx][starts + counts // 2]


def cluster_features(
    xyz: np.ndarray, height: np.ndarray, order: np.ndarray, clusters: Clusters, max_height_m: float
) -> np.ndarray:
    """(C, F) geometric features of each cluster (all in m, counts, or fractions).

    Box length, width, height; range and bearing-free position (range, box bottom above
    ground); point count (log) and count times range^2 (density corrected for range);
    height statistics above ground (min, mean, std, max); the spread of the points across
    the box (fill of the footprint); a normalised histogram of heights in ``HEIGHT_BINS`` bins;
    the xy spread (m) and share of points in each third of the cluster's own height.
    """
    c = len(clusters)
    if c == 0:
        return np.zeros((0, N_FEATURES))
    counts = clusters.counts.astype(float)
    seg = np.repeat(np.arange(c), clusters.counts)
    h = height[order]
    p = xyz[order]
    b = clusters.boxes
    rng = np.hypot(b[:, 0], b[:, 1])
    mean_h = np.bincount(seg, h, c) / counts
    std_h = np.sqrt(np.maximum(np.bincount(seg, h * h, c) / counts - mean_h**2, 0.0))
    starts = np.concatenate([[0], np.cumsum(clusters.counts)[:-1]])
    min_h = np.minimum.reduceat(h, starts)
    max_h = np.maximum.reduceat(h, starts)
    # spread of the points in xy around their mean, relative to the box diagonal
    mx, my = np.bincount(seg, p[:, 0], c) / counts, np.bincount(seg, p[:, 1], c) / counts
    sxy = np.sqrt(np.bincount(seg, (p[:, 0] - mx[seg]) ** 2 + (p[:, 1] - my[seg]) ** 2, c) / counts)
    diag = np.hypot(b[:, 4], b[:, 5]) + 1e-3
    bins = np.clip((h / max_height_m * HEIGHT_BINS).astype(np.int64), 0, HEIGHT_BINS - 1)
    hist = (
        np.bincount(seg * HEIGHT_BINS + bins, minlength=c * HEIGHT_BINS).reshape(c, HEIGHT_BINS)
        / counts[:, None]
    )
    # the outline: xy spread in the lower, middle and upper third of the cluster's own height
    # (legs, torso and head; wheels, basket and handle; a trunk's constant, a bush's bulge)
    rel = (h - min_h[seg]) / (max_h - min_h + 1e-6)[seg]
    band = seg * BANDS + np.minimum((rel * BANDS).astype(np.int64), BANDS - 1)
    d2 = (p[:, 0] - mx[seg]) ** 2 + (p[:, 1] - my[seg]) ** 2
    n_band = np.bincount(band, minlength=c * BANDS).reshape(c, BANDS)
    spread = np.sqrt(np.bincount(band, d2, c * BANDS).reshape(c, BANDS) / np.maximum(n_band, 1))
    return np.column_stack(
        [b[:, 4], b[:, 5], b[:, 6], rng, np.log(counts), np.log1p(counts * (rng / 10.0) ** 2),
         min_h, mean_h, std_h, max_h, sxy, sxy / diag, b[:, 4] * b[:, 5], hist, spread,
         n_band / counts[:, None]]
    )  # fmt: skip


def cluster_point_sets(
    xyz: np.ndarray,
    height: np.ndarray,
    order: np.ndarray,
    clusters: Clusters,
    which: np.ndarray,
    n_points: int,
) -> np.ndarray:
    """(len(which), n_points, 3) float32 points of clusters ``which`` in their own box frame.

    Columns: along the box's length and across it from the box centre (m), and height above
    the ground surface (m). Each cluster gives ``n_points`` of its points evenly spaced in its
    scan order (a larger cluster is thinned; a smaller one repeats its points, which leaves a
    max-pool over the points unchanged): deterministic, and no loop over clusters.
    """
    which = np.asarray(which, np.int64)
    if len(which) == 0:
        return np.zeros((0, n_points, 3), np.float32)
    starts = np.concatenate([[0], np.cumsum(clusters.counts)[:-1]])[which]
    counts = clusters.counts[which]
    pick = order[starts[:, None] + (np.arange(n_points)[None, :] * counts[:, None]) // n_points]
    b = clusters.boxes[which]
    c, s = np.cos(b[:, 3])[:, None], np.sin(b[:, 3])[:, None]
    dx, dy = xyz[pick, 0] - b[:, 0:1], xyz[pick, 1] - b[:, 1:2]
    return np.stack([dx * c + dy * s, dy * c - dx * s, height[pick]], axis=-1).astype(np.float32)


#: Names of the feature columns (the classifier's JSON records them).
FEATURE_NAMES = (
    "length_m", "width_m", "height_m", "range_m", "log_points", "log_points_range2",
    "min_height_m", "mean_height_m", "std_height_m", "max_height_m", "xy_spread_m", "xy_spread_ratio",
    "footprint_m2", *(f"height_hist_{i}" for i in range(HEIGHT_BINS)),
    *(f"band_spread_m_{i}" for i in range(3)), *(f"band_share_{i}" for i in range(3)),
)  # fmt: skip
N_FEATURES = len(FEATURE_NAMES)
