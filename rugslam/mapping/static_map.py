"""An incremental voxel map: per-voxel point sums, counts, intensity sums and the sweeps that added.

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

from rugslam.geometry import _BITS, _OFFSET, points_in_boxes, sort_by_voxel, voxel_keys
from rugslam.mapping.voxel_hash import VoxelHash

__all__ = ["StaticMap", "VoxelGroups", "group_by_voxel", "points_in_boxes"]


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
        idx = np.repeat(lo - (np.cumsum(n) - n), n) + np.arange(int(n.sum()))  # each run from its lo
        return self.order[idx]


def group_by_voxel(points: np.ndarray, voxel_m: float) -> VoxelGroups:
    """Group (N, 3) points by their ``voxel_m`` voxel (keys as :func:`rugslam.geometry.voxel_keys`).

    One sort of the sweep only, O(N log N) in the sweep (:func:`rugslam.geometry.sort_by_voxel`).
    """
    pts = np.asarray(points, np.float64)
    n = len(pts)
    if n == 0:
        z = np.zeros(0, np.int64)
        return VoxelGroups(z, z, z, z, np.zeros(1, np.int64))
    s = sort_by_voxel(pts, voxel_m)
    starts = np.append(np.flatnonzero(s.first()), n).astype(np.int64)
    counts = np.diff(starts)
    inverse = np.empty(n, np.int64)
    # voxel v's points are order[starts[v]:starts[v + 1]] (a repeat: cheaper than a cumsum)
    inverse[s.order] = np.repeat(np.arange(len(counts), dtype=np.int64), counts)
    # the distinct voxels' global keys, from their local ones (lexicographic either way, so sorted)
    u = s.local[starts[:-1]]
    k2 = u % s.extent[2] + s.low[2] + _OFFSET
    u = u // s.extent[2]
    k1 = u % s.extent[1] + s.low[1] + _OFFSET
    k0 = u // s.extent[1] + s.low[0] + _OFFSET
    keys = (k0 << (2 * _BITS)) | (k1 << _BITS) | k2
    return VoxelGroups(keys, inverse, counts, s.order, starts)


def _grown(a: np.ndarray, n: int) -> np.ndarray:
    if len(a) >= n:
        return a
    out = np.zeros((max(n, 2 * len(a), 1024),) + a.shape[1:], a.dtype)
    out[: len(a)] = a
    return out


# columns of StaticMap's value block: one 64-byte row per voxel slot, the block aligned to 64
# bytes (_grown_block), so a row is one cache line: a sweep's gather and scatter of its voxels'
# rows, random over a block of tens of MB, miss the cache once per row, not twice
_SX, _SY, _SZ, _INT, _CNT, _HITS, _FIRST, _SEEN = range(8)
_COLS = 8
_ROW = np.dtype((np.void, 8 * _COLS))  # a whole row as one item: 1-D fancy indexing moves it at once
_LINE = 64  # bytes, a cache line


def _grown_block(a: np.ndarray, n: int) -> np.ndarray:
    """:func:`_grown` for the (slots, _COLS) float64 block, its rows on cache-line boundaries."""
    if len(a) >= n:
        return a
    rows = max(n, 2 * len(a), 1024)
    raw = np.zeros(rows * _COLS + _LINE // 8)
    skip = (-raw.ctypes.data % _LINE) // 8  # float64s before the first aligned address
    out = raw[skip : skip + rows * _COLS].reshape(rows, _COLS)
    out[: len(a)] = a
    return out


# columns of the removed layer (raw = kept + removed)
_R_INT, _R_CNT = 3, 4


def _put_rows(block: np.ndarray, rows: np.ndarray, values: np.ndarray) -> None:
    """block[rows] = values for distinct rows of a C-contiguous (n, _COLS) float64 block.

    Why: numpy's 2-D fancy assignment goes element by element (some 5x slower); viewed as one
    _ROW-sized item per row, the same assignment is one copy per row."""
    block.view(_ROW).ravel()[rows] = np.ascontiguousarray(values).view(_ROW).ravel()


class StaticMap:
    """Voxel centroids of map-frame points, insertable per sweep and deletable box-wise.

    Per slot, one row of a float64 block holds the kept points' sums (m), intensity sum, count,
    the sweeps that brought kept points (hits), the sweep that created it and the sweeps that
    brought any point, kept or removed (seen): a sweep's update is one gather and one scatter
    of whole rows (counts are exact in float64 below 2^53). With ``keep_raw`` a second layer
    holds what was removed (box deletion moves the kept sums there, and a caller's removed
    points go there), so the raw map (every point) is kept + removed, sharing one index; that
    layer is touched only where points were removed.
    """

    def __init__(self, voxel_m: float, capacity: int = 1 << 16, keep_raw: bool = False) -> None:
        if voxel_m <= 0:
            raise ValueError(f"voxel size must be positive, got {voxel_m} m")
        self.voxel_m = float(voxel_m)
        self.keep_raw = keep_raw
        self.index = VoxelHash(capacity)
        self._block = np.zeros((0, _COLS))  # per slot: see _SX.._SEEN
        self._removed = np.zeros((0, 5))  # per slot: removed sums (3) m, intensity sum, count

    # per-slot views of the block (float64; counts, hits and sweeps hold exact integers)
    @property
    def _sums(self) -> np.ndarray:
        return self._block[:, _SX : _SZ + 1]

    @property
    def _counts(self) -> np.ndarray:
        return self._block[:, _CNT]

    @property
    def _intensity(self) -> np.ndarray:
        return self._block[:, _INT]

    @property
    def _hits(self) -> np.ndarray:
        return self._block[:, _HITS]

    def __len__(self) -> int:
        """Voxels holding kept points."""
        return int(np.count_nonzero(self._counts[self.index.items()[1]])) if len(self.index) else 0

    @property
    def nbytes(self) -> int:
        """Bytes held by the map's arrays (table and values): grows with the voxels, not the sweeps."""
        arrays = (self.index._table, self._block, self._removed)
        return int(sum(a.nbytes for a in arrays))

    def add(self, points: np.ndarray, intensity: np.ndarray | None = None, sweep: int = 0) -> None:
        """Insert (N, 3) map-frame points (m), optionally with their intensities (N,);
        non-finite points are skipped. ``sweep`` is the index recorded for the voxels it creates."""
        points = np.asarray(points, dtype=np.float64)[:, :3]
        ok = np.all(np.isfinite(points), axis=1)
        points = points[ok]
        if len(points) == 0:
            return
        groups = group_by_voxel(points, self.voxel_m)
        inten = None if intensity is None else groups.sums(np.asarray(intensity, np.float64)[ok])
        self.add_groups(groups.keys, groups.sums(points), groups.counts, inten, sweep)

    def slots_of(self, keys: np.ndarray) -> np.ndarray:
        """Slot of each voxel key (-1 where the map has no entry)."""
        return self.index.lookup(np.asarray(keys, np.int64))

    def rows_at(self, slots: np.ndarray) -> np.ndarray:
        """A copy of each slot's value row (V, _COLS) (zeros for -1): read once for a sweep, its
        decision reads them (:meth:`hits_of`) and :meth:`add_groups` writes them back."""
        if len(self._block) == 0:
            return np.zeros((len(slots), _COLS))
        rows = np.take(self._block, np.maximum(slots, 0), axis=0)
        rows[slots < 0] = 0.0
        return rows

    @staticmethod
    def hits_of(rows: np.ndarray) -> np.ndarray:
        """Sweeps that brought kept points, per value row of :meth:`rows_at` (int64)."""
        return rows[:, _HITS].astype(np.int64)

    def add_groups(
        self,
        keys: np.ndarray,
        sums: np.ndarray,
        counts: np.ndarray,
        intensity_sums: np.ndarray | None = None,
        sweep: int = 0,
        slots: np.ndarray | None = None,
        removed: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None] | None = None,
        rows: np.ndarray | None = None,
    ) -> np.ndarray:
        """Insert pre-grouped points: distinct voxel keys (V,), their kept points' sums (V, 3) m,
        counts (V,) (0 allowed) and intensity sums (V,); ``slots`` from :meth:`slots_of` when
        the caller looked them up already, and ``rows`` their :meth:`rows_at` (unchanged since:
        they are updated and written back, not read again); ``removed``: for the raw layer
        (``keep_raw`` maps), the points of these voxels that were not kept, as (rows into
        ``keys`` (R,), their sums (R, 3) m, counts (R,), intensity sums (R,) or None). Returns
        each voxel's slot."""
        given = slots is not None and rows is not None
        slots = self.slots_of(keys) if slots is None else slots.copy()
        new = slots < 0
        slots[new] = self.index.insert(keys[new])
        n = self.index.slot_capacity
        self._block = _grown_block(self._block, n)
        # a new voxel's slot is fresh or was freed (zeroed): its row starts at zeros either way
        rows = rows if given else np.take(self._block, slots, axis=0)
        rows[:, _SX : _SZ + 1] += sums
        if intensity_sums is not None:
            rows[:, _INT] += intensity_sums
        rows[:, _CNT] += counts
        rows[:, _HITS] += counts > 0
        rows[new, _FIRST] = sweep
        rows[:, _SEEN] += 1  # every voxel passed had points (kept or removed)
        _put_rows(self._block, slots, rows)
        if self.keep_raw:
            self._removed = _grown(self._removed, n)
            if removed is not None and len(removed[0]):
                r = slots[removed[0]]  # distinct
                self._removed[r, 0:3] += removed[1]
                self._removed[r, _R_CNT] += removed[2]
                if removed[3] is not None:
                    self._removed[r, _R_INT] += removed[3]
        return slots

    def counts_at(self, slots: np.ndarray) -> np.ndarray:
        """Kept points in each slot (0 for -1)."""
        if len(self._block) == 0:
            return np.zeros(len(slots), np.int64)
        return np.where(slots >= 0, self._counts[np.maximum(slots, 0)], 0).astype(np.int64)

    def hits_at(self, slots: np.ndarray) -> np.ndarray:
        """Sweeps (add calls) that brought kept points to each slot (0 for -1)."""
        if len(self._block) == 0:
            return np.zeros(len(slots), np.int64)
        return np.where(slots >= 0, self._hits[np.maximum(slots, 0)], 0).astype(np.int64)

    def history_at(self, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per slot (-1: none): the sweep that created it (-1 for none) and the sweeps that
        brought it any point (kept or removed; 0 for none)."""
        if len(self._block) == 0:
            return np.full(len(slots), -1, np.int64), np.zeros(len(slots), np.int64)
        rows = np.take(self._block, np.maximum(slots, 0), axis=0)
        none = slots < 0
        first = np.where(none, -1, rows[:, _FIRST]).astype(np.int64)
        return first, np.where(none, 0, rows[:, _SEEN]).astype(np.int64)

    def counts_of(self, keys: np.ndarray) -> np.ndarray:
        """Kept points accumulated in each voxel key (0 where the map has none)."""
        return self.counts_at(self.slots_of(keys))

    def remove_keys(self, keys: np.ndarray) -> int:
        """Delete voxels' kept points by key (the raw layer keeps them); how many held some."""
        keys = np.unique(np.asarray(keys, np.int64))
        slots = self.slots_of(keys)
        had = self.counts_at(slots) > 0
        s = slots[slots >= 0]
        if self.keep_raw:  # raw = kept + removed stays whole
            self._removed[s, 0:3] += self._block[s, _SX : _SZ + 1]
            self._removed[s, _R_INT] += self._block[s, _INT]
            self._removed[s, _R_CNT] += self._block[s, _CNT]
        self._block[s, _SX : _HITS + 1] = 0.0
        if not self.keep_raw:
            self._block[s] = 0.0  # the slots are freed: no history passes to their next voxel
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

    def _raw(self) -> tuple[np.ndarray, np.ndarray]:
        """Slots with any point, and their raw (kept + removed) rows: sums (3), intensity, count."""
        if not self.keep_raw:
            raise ValueError("this map keeps no raw layer (keep_raw=False)")
        s = np.sort(self.index.items()[1])
        raw = self._removed[s].copy()
        raw[:, 0:3] += self._block[s, _SX : _SZ + 1]
        raw[:, _R_INT] += self._block[s, _INT]
        raw[:, _R_CNT] += self._block[s, _CNT]
        some = raw[:, _R_CNT] > 0
        return s[some], raw[some]

    @property
    def raw_points(self) -> np.ndarray:
        """(M, 3) m, centroids of every point ever added (``keep_raw`` maps)."""
        _, raw = self._raw()
        return raw[:, 0:3] / raw[:, _R_CNT, None]

    @property
    def raw_intensities(self) -> np.ndarray:
        """(M,) mean intensity of every point ever added, in the order of ``raw_points``."""
        _, raw = self._raw()
        return raw[:, _R_INT] / raw[:, _R_CNT]
