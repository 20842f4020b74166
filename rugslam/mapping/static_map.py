"""An incremental voxel map: per-voxel point sums, counts, intensity sums and last-seen sweep.

Each ``voxel_m`` cube that received points is one entry of a :class:`VoxelHash`; its values
live in dense arrays indexed by the entry's slot. Inserting a sweep costs O(points of the
sweep): the points are grouped by voxel (one sort of the sweep's keys), the sweep's voxels
are looked up, the new ones added, and sums/counts updated by slot. The map's memory follows
the number of occupied voxels, i.e. the area mapped, however many sweeps see it; deleted
voxels (``remove_box``) give their slots back. ``points`` are the voxel centroids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.geometry import voxel_keys
from rugslam.mapping.voxel_hash import VoxelHash


@dataclass
class VoxelGroups:
    """Points grouped by voxel: ``keys[inverse[i]]`` is point i's voxel."""

    keys: np.ndarray  # (V,) int64, sorted
    inverse: np.ndarray  # (N,) int64 voxel of each point
    counts: np.ndarray  # (V,) int64 points per voxel
    order: np.ndarray  # (N,) point indices sorted by voxel
    starts: np.ndarray  # (V + 1,) voxel v's points are order[starts[v]:starts[v + 1]]

    def __len__(self) -> int:
        return int(self.keys.shape[0])

    def sums(self, values: np.ndarray) -> np.ndarray:
        """Per-voxel sums of per-point values (N,) or (N, D)."""
        if values.ndim == 1:
            return np.bincount(self.inverse, values, len(self.keys))
        return np.stack(
            [np.bincount(self.inverse, values[:, a], len(self.keys)) for a in range(values.shape[1])], 1
        )

    def members(self, voxels: np.ndarray) -> np.ndarray:
        """Indices of the points in the given voxels (concatenated)."""
        voxels = np.asarray(voxels, np.int64)
        if len(voxels) == 0:
            return np.zeros(0, np.int64)
        lo, hi = self.starts[voxels], self.starts[voxels + 1]
        n = hi - lo
        idx = np.repeat(lo - np.r_[0, np.cumsum(n)[:-1]], n) + np.arange(int(n.sum()))
        return self.order[idx]


def group_by_voxel(points: np.ndarray, voxel_m: float) -> VoxelGroups:
    """Group (N, 3) points by their ``voxel_m`` voxel (one argsort of the keys, O(N log N) in
    the sweep only)."""
    keys = voxel_keys(np.asarray(points, np.float64)[:, :3], voxel_m)
    order = np.argsort(keys)
    sorted_keys = keys[order]
    first = np.r_[True, sorted_keys[1:] != sorted_keys[:-1]] if len(keys) else np.zeros(0, bool)
    starts = np.r_[np.flatnonzero(first), len(keys)].astype(np.int64)
    inverse = np.empty(len(keys), np.int64)
    inverse[order] = np.cumsum(first) - 1
    return VoxelGroups(sorted_keys[first], inverse, np.diff(starts), order, starts)


def _grown(a: np.ndarray, n: int) -> np.ndarray:
    if len(a) >= n:
        return a
    out = np.zeros((max(n, 2 * len(a), 1024),) + a.shape[1:], a.dtype)
    out[: len(a)] = a
    return out


def points_in_boxes(
    points: np.ndarray, boxes: np.ndarray, margins: np.ndarray | float, floor_margin_m: float
) -> np.ndarray:
    """Whether each point (M, 3) lies in its own upright box (M, 7) ``x y z yaw l w h`` (or one
    box (7,) for all), grown by its margin (m) sideways and on top and by ``floor_margin_m``
    below (a small floor margin spares the ground under an object)."""
    points = np.asarray(points, np.float64)[:, :3]
    boxes = np.broadcast_to(np.asarray(boxes, np.float64), (len(points), 7))
    rel = points - boxes[:, :3]
    c, s = np.cos(boxes[:, 3]), np.sin(boxes[:, 3])
    along = c * rel[:, 0] + s * rel[:, 1]
    across = -s * rel[:, 0] + c * rel[:, 1]
    half_h = boxes[:, 6] / 2
    return (
        (np.abs(along) <= boxes[:, 4] / 2 + margins)
        & (np.abs(across) <= boxes[:, 5] / 2 + margins)
        & (rel[:, 2] <= half_h + margins)
        & (rel[:, 2] >= -half_h - floor_margin_m)
    )


class StaticMap:
    """Voxel centroids of map-frame points, insertable per sweep and deletable box-wise.

    With ``keep_raw`` the same voxels also accumulate a second, never-deleted layer (every
    point, removed or not: the raw map), sharing one index, so a sweep is looked up once.
    """

    def __init__(self, voxel_m: float, capacity: int = 1 << 16, keep_raw: bool = False) -> None:
        if voxel_m <= 0:
            raise ValueError(f"voxel size must be positive, got {voxel_m} m")
        self.voxel_m = float(voxel_m)
        self.keep_raw = keep_raw
        self.index = VoxelHash(capacity)
        self._sums = np.zeros((0, 3))  # m, per slot
        self._counts = np.zeros(0, np.int64)  # points, per slot (0: no kept point)
        self._intensity = np.zeros(0)  # per slot, sum of intensities
        self._last_seen = np.zeros(0, np.int64)  # per slot, the last sweep index that added to it
        self._hits = np.zeros(0, np.int64)  # per slot, add calls (sweeps) that brought kept points
        self._raw_sums = np.zeros((0, 3))  # the raw layer (keep_raw only)
        self._raw_counts = np.zeros(0, np.int64)
        self._raw_intensity = np.zeros(0)

    def __len__(self) -> int:
        """Voxels holding kept points."""
        return int(np.count_nonzero(self._counts[self.index.items()[1]])) if len(self.index) else 0

    @property
    def nbytes(self) -> int:
        """Bytes held by the map's arrays (table and values): grows with the voxels, not the sweeps."""
        arrays = (
            self.index._keys, self.index._slots, self._sums, self._counts, self._intensity, self._last_seen,
            self._hits,
            self._raw_sums, self._raw_counts, self._raw_intensity,
        )  # fmt: skip
        return int(sum(a.nbytes for a in arrays))

    def add(self, points: np.ndarray, intensity: np.ndarray | None = None, sweep: int = 0) -> None:
        """Insert (N, 3) map-frame points (m), optionally with their intensities (N,);
        non-finite points are skipped. ``sweep`` stamps the voxels' last-seen counter."""
        points = np.asarray(points, dtype=np.float64)[:, :3]
        ok = np.all(np.isfinite(points), axis=1)
        points = points[ok]
        if len(points) == 0:
            return
        groups = group_by_voxel(points, self.voxel_m)
        inten = None if intensity is None else groups.sums(np.asarray(intensity, np.float64)[ok])
        sums = groups.sums(points)
        raw = (sums, groups.counts, inten) if self.keep_raw else None
        self.add_groups(groups.keys, sums, groups.counts, inten, sweep, raw=raw)

    def slots_of(self, keys: np.ndarray) -> np.ndarray:
        """Slot of each voxel key (-1 where the map has no entry)."""
        return self.index.lookup(np.asarray(keys, np.int64))

    def add_groups(
        self,
        keys: np.ndarray,
        sums: np.ndarray,
        counts: np.ndarray,
        intensity_sums: np.ndarray | None = None,
        sweep: int = 0,
        slots: np.ndarray | None = None,
        raw: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
    ) -> np.ndarray:
        """Insert pre-grouped points: distinct voxel keys (V,), their kept points' sums (V, 3) m,
        counts (V,) (0 allowed) and intensity sums (V,); ``slots`` from :meth:`slots_of` when
        the caller looked them up already; ``raw`` the same three for every point of the voxels
        (``keep_raw`` maps). Returns each voxel's slot."""
        slots = self.slots_of(keys) if slots is None else slots.copy()
        new = slots < 0
        slots[new] = self.index.insert(keys[new])
        n = self.index.slot_capacity
        self._sums, self._counts = _grown(self._sums, n), _grown(self._counts, n)
        self._intensity, self._last_seen = _grown(self._intensity, n), _grown(self._last_seen, n)
        self._hits = _grown(self._hits, n)
        self._hits[slots[counts > 0]] += 1
        self._sums[slots] += sums  # slots are distinct: plain fancy-index updates are exact
        self._counts[slots] += counts
        if intensity_sums is not None:
            self._intensity[slots] += intensity_sums
        self._last_seen[slots] = sweep
        if raw is not None:
            self._raw_sums, self._raw_counts = _grown(self._raw_sums, n), _grown(self._raw_counts, n)
            self._raw_intensity = _grown(self._raw_intensity, n)
            self._raw_sums[slots] += raw[0]
            self._raw_counts[slots] += raw[1]
            if raw[2] is not None:
                self._raw_intensity[slots] += raw[2]
        return slots

    def counts_at(self, slots: np.ndarray) -> np.ndarray:
        """Kept points in each slot (0 for -1)."""
        if len(self._counts) == 0:
            return np.zeros(len(slots), np.int64)
        return np.where(slots >= 0, self._counts[np.maximum(slots, 0)], 0)

    def hits_at(self, slots: np.ndarray) -> np.ndarray:
        """Sweeps (add calls) that brought kept points to each slot (0 for -1)."""
        if len(self._hits) == 0:
            return np.zeros(len(slots), np.int64)
        return np.where(slots >= 0, self._hits[np.maximum(slots, 0)], 0)

    def counts_of(self, keys: np.ndarray) -> np.ndarray:
        """Kept points accumulated in each voxel key (0 where the map has none)."""
        return self.counts_at(self.slots_of(keys))

    def remove_keys(self, keys: np.ndarray) -> int:
        """Delete voxels' kept points by key (the raw layer keeps its own); how many held some."""
        keys = np.unique(np.asarray(keys, np.int64))
        slots = self.slots_of(keys)
        had = self.counts_at(slots) > 0
        s = slots[slots >= 0]
        self._sums[s], self._counts[s], self._intensity[s], self._hits[s] = 0.0, 0, 0.0, 0
        if not self.keep_raw:
            self.index.delete(keys)  # the slots return to the free list
        return int(had.sum())

    def remove_box(self, box: np.ndarray, margin_m: float = 0.0, floor_margin_m: float | None = None) -> int:
        """Delete every voxel whose centroid lies in the upright box ``x y z yaw l w h`` (m, rad)
        grown by the margins (see :func:`points_in_boxes`); how many were deleted. Costs the voxels
        of the box's bounding cube, not the map."""
        box = np.asarray(box, np.float64)
        floor = margin_m if floor_margin_m is None else floor_margin_m
        r = np.hypot(box[4] / 2 + margin_m, box[5] / 2 + margin_m)
        lo = np.array([box[0] - r, box[1] - r, box[2] - box[6] / 2 - floor])
        hi = np.array([box[0] + r, box[1] + r, box[2] + box[6] / 2 + margin_m])
        i0, i1 = np.floor(lo / self.voxel_m).astype(np.int64), np.floor(hi / self.voxel_m).astype(np.int64)
        axes = [np.arange(a, b + 1) for a, b in zip(i0, i1, strict=True)]
        centres = (np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3) + 0.5) * self.voxel_m
        keys = voxel_keys(centres, self.voxel_m)
        slots = self.slots_of(keys)
        present = self.counts_at(slots) > 0
        keys, slots = keys[present], slots[present]
        centroids = self._sums[slots] / self._counts[slots, None]
        inside = points_in_boxes(centroids, box, margin_m, floor)
        return self.remove_keys(keys[inside])

    def _live_slots(self) -> np.ndarray:
        s = np.sort(self.index.items()[1])
        return s[self._counts[s] > 0]

    @property
    def points(self) -> np.ndarray:
        """(M, 3) m, one centroid per voxel holding kept points."""
        s = self._live_slots()
        return self._sums[s] / self._counts[s, None]

    @property
    def intensities(self) -> np.ndarray:
        """(M,) mean intensity per voxel, in the order of ``points``."""
        s = self._live_slots()
        return self._intensity[s] / self._counts[s]

    @property
    def last_seen(self) -> np.ndarray:
        """(M,) the last sweep index that added points to each voxel, in the order of ``points``."""
        return self._last_seen[self._live_slots()]

    def _raw_slots(self) -> np.ndarray:
        if not self.keep_raw:
            raise ValueError("this map keeps no raw layer (keep_raw=False)")
        s = np.sort(self.index.items()[1])
        return s[self._raw_counts[s] > 0]

    @property
    def raw_points(self) -> np.ndarray:
        """(M, 3) m, centroids of every point ever added (``keep_raw`` maps)."""
        s = self._raw_slots()
        return self._raw_sums[s] / self._raw_counts[s, None]

    @property
    def raw_intensities(self) -> np.ndarray:
        """(M,) mean intensity of every point ever added, in the order of ``raw_points``."""
        s = self._raw_slots()
        return self._raw_intensity[s] / self._raw_counts[s]
