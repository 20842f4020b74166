"""The clean static map, online: remove dynamic points by tracks and by residual + free space.

:class:`StaticMapper` owns the whole flow the pipeline calls once per sweep:

    mapper = StaticMapper(cfg.mapping, voxel_m=cfg.slam.map_export_voxel_m)
    for each sweep:  done = mapper.add_sweep(index, points_map, times_ns, valid, tracks, T_map_lidar)
    done += mapper.finish()          # (index, labels uint32 per input point) for every sweep
    mapper.static_points(), mapper.raw_points()

**Delay buffer.** A sweep is held for ``delay_sweeps`` sweeps before it is decided and
committed, so that what is learnt later still applies to it: a track confirmed at sweep k
(the paper: 3 measured frames) has its box extrapolated back over its tentative frames, a
track re-found after misses is interpolated across the gap, and the rays of the following
sweeps give free-space evidence about where an object has just been.

**By tracks.** Every valid point inside a tracked box, the box taken at the point's own time
(:mod:`rugslam.mapping.track_boxes`: interpolated, extrapolated back ``backward_horizon_s``
and forward ``forward_horizon_s`` after the last report, by the predicted future when given;
a mover's reach the ``mover_*_horizon_s``), grown by ``box_margin_m`` (+ ``position_std_k``
stds), with only ``floor_margin_m`` below. A new track that continues a lost one
(:mod:`rugslam.mapping.track_links`, ``bridge_max_gap_s``) is bridged: the box interpolated
over the gap's sweeps still in the delay buffer.
Tracks that never moved (a parked trolley) are removed too, by default
(``remove_stationary``): the tracker reports only the dynamic classes, such an object is not
infrastructure (it will be gone on the next visit), and the benchmark's truth counts every
actor as dynamic. On a track's first report the committed map voxels inside its box are
deleted (``delete_on_birth``): an object that stood still while it was far and undetected
left voxels that no later sweep's labels can take back.

**By low-score detections** (``detection_min_score``, off by default). The tracker wants only
sure detections (a false track costs MOTA), the map wants every object's points out: the
pipeline hands the mapper, with each sweep, the boxes (in ``map``, at the sweep's time) of the
person / trolley / other detections scoring at least ``detection_min_score``, also those the
tracker never saw, and every valid point of that sweep inside one (grown by ``box_margin_m``,
``floor_margin_m`` below) is removed. The scene memory's static evidence has already vetoed
candidates: a cluster seen occupied long before (a trunk) is clutter before any score is read
(:mod:`rugslam.objects.detection.context`).

**By residual + free space** (for what detection missed). Per voxel of the sweep (``voxel_m``,
at its points' mean time): a voxel that the static map already holds is explained; otherwise
its residual against the map's local plane, s = r_plane / sqrt(||P||)
(:mod:`rugslam.mapping.surface`), must exceed ``residual_threshold`` (no surface: s = inf) to
make it a candidate, and a candidate is removed only if the rays of at least
``min_free_sweeps`` other sweeps (the ``free_history_sweeps`` before it and the delayed ones
after it, at most ``free_future_sweeps`` of them; :mod:`rugslam.mapping.visibility`) passed
through its place: seen free, so something moved there. A candidate in space no ray has
crossed is new static structure coming into view, and is kept.

Labels are per input point (9 static, 251 moving, 0 where not valid); the maps hold voxel
centroids of the kept points (static) and of every valid point (raw).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rugslam.config import MappingConfig
from rugslam.geometry import _BITS, _OFFSET
from rugslam.io.labels import moving_labels
from rugslam.mapping.static_map import StaticMap, VoxelGroups, group_by_voxel, points_in_boxes
from rugslam.mapping.surface import SurfaceCells
from rugslam.mapping.track_boxes import BoxSettings, TrackBoxes
from rugslam.mapping.track_links import TrackLinker
from rugslam.mapping.visibility import FreeSpace
from rugslam.types import NS_PER_S, Futures, TrackedObject

#: Stages timed per sweep (StaticMapper.timing_ms).
STAGES = ("group", "range_image", "tracks", "detections", "lookup", "residual", "insert")


@dataclass
class _Pending:
    """A sweep waiting in the delay buffer."""

    index: int
    n_input: int  # points of the input sweep (labels cover them all)
    valid_idx: np.ndarray  # (M,) indices of the valid input points
    points: np.ndarray  # (M, 3) m in map
    times_ns: np.ndarray  # (M,) int64
    intensity: np.ndarray | None  # (M,)
    groups: VoxelGroups
    sums: np.ndarray  # (V, 3) m, per voxel
    centroids: np.ndarray  # (V, 3) m
    seen: bool  # its range image is held (it had a sensor pose)
    boxes: np.ndarray | None = None  # (K, 7) m, rad: its detection boxes in map (detection_min_score)


@dataclass
class SweepCounts:
    """What the mapper decided for one sweep (for reports and tuning)."""

    index: int
    points: int
    by_tracks: int
    by_residual: int
    candidates: int
    ms: float
    by_detections: int = 0  # removed by low-score detection boxes and by no track


def box_settings(cfg: MappingConfig) -> BoxSettings:
    return BoxSettings(
        cfg.box_margin_m,
        cfg.floor_margin_m,
        cfg.position_std_k,
        cfg.backward_horizon_s,
        cfg.forward_horizon_s,
        cfg.extrapolation_growth_mps,
        cfg.remove_stationary,
        cfg.stationary_travel_m,
        cfg.mover_backward_horizon_s,
        cfg.mover_forward_horizon_s,
        cfg.mover_min_speed_mps,
    )


def _x_band_keys(x0: float, x1: float, voxel_m: float) -> np.ndarray:
    """The voxel keys (rugslam.geometry.voxel_keys) that bound every voxel with x index in
    [floor(x0 / voxel_m), floor(x1 / voxel_m)]: the x index is the keys' highest field."""
    i0, i1 = np.floor(np.array([x0, x1]) / voxel_m).astype(np.int64) + _OFFSET
    return np.array([i0, i1 + 1], np.int64) << (2 * _BITS)


class StaticMapper:
    """Per-sweep dynamic-point removal, labels, and the incremental static and raw maps."""

    def __init__(self, cfg: MappingConfig | None = None, voxel_m: float = 0.2) -> None:
        self.cfg = cfg or MappingConfig()
        self.voxel_m = float(voxel_m)
        self.map = StaticMap(voxel_m, keep_raw=True)  # kept points, and every point (raw layer)
        self.surface = SurfaceCells(self.cfg.surface_cell_m)
        self.tracks = TrackBoxes(box_settings(self.cfg))
        c = self.cfg
        self.links = TrackLinker(c.bridge_max_gap_s, c.bridge_gate_m, c.bridge_gate_mps)
        self._pending: deque[_Pending] = deque()
        # range images of the history + pending sweeps (one more: the sweep being committed)
        held = self.cfg.free_history_sweeps + self.cfg.delay_sweeps + 3
        self.free = FreeSpace(self.cfg.range_image_resolution_deg, held)
        self.counts: list[SweepCounts] = []  # one per committed sweep
        self.ms: list[float] = []  # per add_sweep / finish call: wall time of the mapper
        # the same calls' CPU time, ms, of the thread that made them (the mapper's own, also in
        # a worker thread: process time would count the other threads' work too)
        self.cpu_ms: list[float] = []
        # CPU ms (this thread's) summed per stage: wall time is noise on a shared machine
        self.stage_ms: dict[str, float] = dict.fromkeys(STAGES, 0.0)

    # -- the pipeline's calls ------------------------------------------------------------

    def add_sweep(
        self,
        index: int,
        points_map: np.ndarray,
        times_ns: np.ndarray,
        valid: np.ndarray | None = None,
        tracks: Sequence[TrackedObject] = (),
        T_map_lidar: np.ndarray | None = None,
        intensity: np.ndarray | None = None,
        futures: Futures | None = None,
        boxes: np.ndarray | None = None,
    ) -> list[tuple[int, np.ndarray]]:
        """Take sweep ``index``; return the sweeps committed now as (index, labels).

        ``points_map`` (N, 3) m: the whole input sweep in bag order, deskewed into ``map``;
        ``times_ns`` (N,) int64 absolute time of each point; ``valid`` (N,) bool (default: the
        finite points), invalid points get label 0; with ``valid``, ``points_map`` (V, 3) and
        ``times_ns`` (V,) may hold the valid points only (V = ``valid.sum()`` < N, in bag order:
        what the pipeline has, so neither side spreads them into N rows and gathers them back;
        a non-finite one among them is still left out); ``tracks``: this sweep's tracked objects
        (boxes and velocities in ``map``); ``T_map_lidar`` (4, 4): the sensor pose the sweep's
        rays leave from (its mid-sweep pose if at hand, else its start pose; without one the
        residual test skips this sweep); ``intensity`` (N,) optional; ``futures``: predicted
        futures of the tracks (in ``map``), optional; ``boxes`` (K, 7) ``x y z yaw l w h`` (m, rad):
        the sweep's detection boxes in ``map`` whose points are removed too (used only where
        ``detection_min_score`` is set).
        """
        started, cpu = time.perf_counter(), time.thread_time()
        lap = time.thread_time()
        points_map = np.asarray(points_map, np.float64)[:, :3]
        times_ns = np.asarray(times_ns, np.int64)
        # one finiteness test on the coordinates' sum: a third of np.all(np.isfinite(...), axis=1)
        ok = np.isfinite(points_map[:, 0] + points_map[:, 1] + points_map[:, 2])
        n = len(points_map)
        compact = valid is not None and len(valid) != n
        if compact:  # the valid points only: idx[i] is row i's place in the sweep
            valid = np.asarray(valid, bool)
            idx = np.flatnonzero(valid)
            if len(idx) != n or len(times_ns) != n:
                raise ValueError(f"{n} points and {len(times_ns)} times for a sweep with {len(idx)} valid")
            n = len(valid)
            rows = None if ok.all() else np.flatnonzero(ok)
            if rows is not None:
                idx = idx[rows]
        else:
            if valid is not None:
                ok &= np.asarray(valid, bool)
            idx = np.flatnonzero(ok)
            rows = None if len(idx) == n else idx
        if rows is None:  # every row given is used: held as given, no copy (callers hand over fresh arrays)
            pts, t = points_map, times_ns
        else:  # np.take: rows gathered some 5x faster than by fancy indexing
            pts, t = np.take(points_map, rows, axis=0), np.take(times_ns, rows)
        groups = group_by_voxel(pts, self.voxel_m)
        sums = groups.sums(pts)
        centroids = sums / np.maximum(groups.counts, 1)[:, None]
        lap = self._lap("group", lap)
        seen = T_map_lidar is not None and self.cfg.clean and self.cfg.residual and len(centroids) > 0
        if seen:
            stamp = int(np.median(t)) if len(t) else 0
            self.free.add(index, centroids, np.asarray(T_map_lidar, float)[:3, 3], stamp)
        lap = self._lap("range_image", lap)
        inten = None
        if intensity is not None:  # the valid rows first, then float64 (a float32 widens exactly)
            inten = np.take(np.asarray(intensity), idx).astype(np.float64, copy=False)
        if boxes is not None and self.cfg.detection_min_score is not None:
            boxes = np.asarray(boxes, np.float64).reshape(-1, 7)
        else:
            boxes = None
        self._pending.append(_Pending(index, n, idx, pts, t, inten, groups, sums, centroids, seen, boxes))
        born = self.tracks.update(tracks, futures)
        for h in born:
            if self.cfg.delete_on_birth:
                self.map.remove_box(h.boxes[-1], self.cfg.box_margin_m, self.cfg.floor_margin_m)
        if born and self.cfg.bridge_max_gap_s > 0:  # an actor found again: the gap is one object
            for b in self.links.bridges(self.tracks.tracks, born):
                self.tracks.tracks[b.track_id] = b
        done = []
        while len(self._pending) > self.cfg.delay_sweeps:
            done.append(self._commit(self._pending.popleft()))
        self.ms.append((time.perf_counter() - started) * 1000)
        self.cpu_ms.append((time.thread_time() - cpu) * 1000)
        return done

    def finish(self) -> list[tuple[int, np.ndarray]]:
        """Commit every sweep still held (end of the bag, or an interrupted run)."""
        started, cpu = time.perf_counter(), time.thread_time()
        done = [self._commit(self._pending.popleft()) for _ in range(len(self._pending))]
        self.ms.append((time.perf_counter() - started) * 1000)
        self.cpu_ms.append((time.thread_time() - cpu) * 1000)
        return done

    def _lap(self, stage: str, since: float) -> float:
        now = time.thread_time()
        self.stage_ms[stage] += (now - since) * 1000
        return now

    def timing_ms(self) -> dict[str, float]:
        """Mean CPU ms (this thread) per committed sweep of each stage (group, range_image, tracks, lookup,
        residual, insert) and their total."""
        n = max(len(self.counts), 1)
        out = {k: v / n for k, v in self.stage_ms.items()}
        out["total"] = sum(out.values())
        return out

    def static_points(self) -> np.ndarray:
        """(M, 3) m, voxel centroids of the kept points (of every point when ``clean`` is off)."""
        return self.map.points if self.cfg.clean else self.map.raw_points

    def static_intensities(self) -> np.ndarray:
        """(M,) mean intensity per voxel of ``static_points`` (0 where none was given)."""
        return self.map.intensities if self.cfg.clean else self.map.raw_intensities

    def raw_intensities(self) -> np.ndarray:
        """(M,) mean intensity per voxel of ``raw_points``."""
        return self.map.raw_intensities

    def raw_points(self) -> np.ndarray:
        """(M, 3) m, voxel centroids of every valid point (the map with everything)."""
        return self.map.raw_points

    # -- one sweep's decision --------------------------------------------------------------

    def _commit(self, p: _Pending) -> tuple[int, np.ndarray]:
        started, lap = time.perf_counter(), time.thread_time()
        dyn = self._by_tracks(p) if self.cfg.clean else np.zeros(len(p.points), bool)
        by_tracks = int(dyn.sum())
        lap = self._lap("tracks", lap)
        by_detections = 0
        if self.cfg.clean and p.boxes is not None and len(p.boxes):
            extra = self._by_detections(p) & ~dyn
            by_detections = int(extra.sum())
            dyn |= extra
        lap = self._lap("detections", lap)
        candidates, by_residual = 0, 0
        slots = self.map.slots_of(p.groups.keys)  # looked up once: residual test and insert
        rows = self.map.rows_at(slots)  # likewise their values, updated and written back by the insert
        hits = self.map.hits_of(rows)  # the sweeps that established each voxel
        lap = self._lap("lookup", lap)
        if self.cfg.clean and self.cfg.residual and p.seen:
            voxel_dyn, candidates = self._by_residual(p, hits)
            # only the few removed voxels' points, not a pass over the whole sweep
            extra = p.groups.members(np.flatnonzero(voxel_dyn))
            extra = extra[~dyn[extra]]
            by_residual = len(extra)
            dyn[extra] = True
        lap = self._lap("residual", lap)
        self._insert(p, dyn, slots, rows, hits)
        if len(p.valid_idx) == p.n_input:  # all valid: the labels are the decisions
            labels = moving_labels(dyn)
        else:
            labels = np.zeros(p.n_input, np.uint32)
            labels[p.valid_idx] = moving_labels(dyn)
        self._lap("insert", lap)
        # images older than the history window are no longer needed
        self.free.drop_before(p.index - self.cfg.free_history_sweeps)
        self.tracks.prune(int(p.times_ns.min()) if len(p.times_ns) else 0)
        self.links.forget(self.tracks.tracks)
        ms = (time.perf_counter() - started) * 1000
        self.counts.append(
            SweepCounts(p.index, len(p.points), by_tracks, by_residual, candidates, ms, by_detections)
        )
        return p.index, labels

    def _by_tracks(self, p: _Pending) -> np.ndarray:
        """Per valid point: inside some track's box at the point's own time.

        The candidate tracks' boxes are computed in two batches (:meth:`TrackBoxes.boxes_of`):
        each track's at the sweep's start, middle and end, for a coarse search of the sweep's
        voxels near it, then at every distinct time of its nearby points, for the exact test."""
        dyn = np.zeros(len(p.points), bool)
        if len(p.points) == 0:
            return dyn
        t0, t1 = int(p.times_ns.min()), int(p.times_ns.max())
        mid = (t0 + t1) // 2
        half_s = (t1 - t0) / 2 / NS_PER_S
        reach = np.sqrt(3) * self.voxel_m
        cands = self.tracks.candidates(t0, t1)
        if not cands:
            return dyn
        three = np.tile(np.array([t0, mid, t1], np.int64), len(cands))
        box3, margin3, valid3 = self.tracks.boxes_of(cands, np.arange(0, 3 * len(cands) + 1, 3), three)
        tracks, members, times, at = [], [], [], []
        n_times = 0
        for i, h in enumerate(cands):
            box, margin = box3[3 * i : 3 * i + 3], margin3[3 * i : 3 * i + 3]
            if not valid3[3 * i : 3 * i + 3].any():
                continue
            # coarse: voxels near the box over the sweep's time span, then exact per point
            speed = float(np.linalg.norm(h.velocities[-1][:2]))
            r = float(np.hypot(box[1, 4], box[1, 5]) / 2 + margin.max() + speed * half_s + reach)
            r += float(np.linalg.norm(box[0, :2] - box[2, :2]))
            zlo = box[:, 2].min() - box[1, 6] / 2 - self.cfg.floor_margin_m - reach
            zhi = box[:, 2].max() + box[1, 6] / 2 + margin.max() + reach
            near = self._near(p, box[1, 0], box[1, 1], r, zlo, zhi)
            if len(near) == 0:
                continue
            # the box at each point's own time, computed once per distinct time: a sweep's
            # points share its columns' firing times (some 100 among an object's thousands)
            t = p.times_ns[near]
            distinct = np.unique(t)  # a plain sort, then the inverse by bisection: no argsort
            tracks.append(h)
            members.append(near)
            times.append(distinct)
            at.append(np.searchsorted(distinct, t) + n_times)
            n_times += len(distinct)
        if not tracks:
            return dyn
        starts = np.concatenate([[0], np.cumsum([len(t) for t in times])])
        boxes, margins, ok = self.tracks.boxes_of(tracks, starts, np.concatenate(times))
        members_all, at_all = np.concatenate(members), np.concatenate(at)
        pts = np.take(p.points, members_all, axis=0)
        inside = ok[at_all] & points_in_boxes(pts, boxes, margins, self.cfg.floor_margin_m, which=at_all)
        dyn[members_all[inside]] = True
        return dyn

    def _near(
        self, p: _Pending, x: float, y: float, r: float, zlo: float = -np.inf, zhi: float = np.inf
    ) -> np.ndarray:
        """Indices of the sweep's points whose voxel centroid lies within ``r`` (m) of ``x, y``
        and between ``zlo`` and ``zhi`` (m): the coarse step before a per-point box test. The
        sweep's voxel keys are sorted by x index first, so the x band is one slice of them."""
        lo, hi = np.searchsorted(p.groups.keys, _x_band_keys(x - r, x + r, self.voxel_m))
        c = p.centroids[lo:hi]
        d2 = (c[:, 0] - x) ** 2 + (c[:, 1] - y) ** 2
        near = lo + np.flatnonzero((d2 <= r * r) & (c[:, 2] >= zlo) & (c[:, 2] <= zhi))
        return p.groups.members(near)

    def _by_detections(self, p: _Pending) -> np.ndarray:
        """Per valid point: inside one of the sweep's detection boxes (grown by the box margins)."""
        dyn = np.zeros(len(p.points), bool)
        margin, floor = self.cfg.box_margin_m, self.cfg.floor_margin_m
        reach = np.sqrt(3) * self.voxel_m  # a voxel's centroid may lie this far from its points
        for box in p.boxes:
            r = float(np.hypot(box[4], box[5]) / 2 + margin + reach)
            members = self._near(p, box[0], box[1], r)  # coarse by voxel, then exact per point
            if len(members) == 0:
                continue
            inside = points_in_boxes(np.take(p.points, members, axis=0), box, margin, floor)
            dyn[members[inside]] = True
        return dyn

    def _by_residual(self, p: _Pending, hits: np.ndarray) -> tuple[np.ndarray, int]:
        """Per voxel of the sweep (``hits``: the map's sweeps at each): unexplained by the static
        map and seen free by other sweeps."""
        c = self.cfg
        # explained: a voxel established by several sweeps (one or two may be an object's
        # passing, and would otherwise explain the same object's next sweeps)
        explained = hits >= c.established_sweeps
        cand = np.flatnonzero(~explained)
        if len(cand):
            s = self.surface.scores(p.centroids[cand], c.residual_sigma_m, c.surface_min_samples)
            cand = cand[s > c.residual_threshold]
        out = np.zeros(len(p.groups), bool)
        if len(cand) == 0:
            return out, 0
        newest = None if c.free_future_sweeps is None else p.index + c.free_future_sweeps
        free, veto = self.free.votes(
            p.centroids[cand], p.index, c.free_margin_m, c.free_margin_per_m, c.occupied_veto_s, newest,
            veto_min_free=c.min_free_sweeps,
        )  # fmt: skip
        out[cand] = (free >= c.min_free_sweeps) & ~veto
        return out, len(cand)

    def _insert(
        self, p: _Pending, dyn: np.ndarray, slots: np.ndarray, values: np.ndarray, before: np.ndarray
    ) -> None:
        g = p.groups
        if len(g) == 0:
            return
        inten = p.intensity
        inten_s = None if inten is None else g.sums(inten)
        sums, counts, removed = p.sums, g.counts, None
        if self.cfg.clean and dyn.any():  # the few removed points' share moved to the raw layer
            out = np.flatnonzero(dyn)
            rows, which = np.unique(g.inverse[out], return_inverse=True)
            r_pts = np.take(p.points, out, axis=0)
            r_sums = np.stack([np.bincount(which, r_pts[:, a], len(rows)) for a in range(3)], 1)
            r_counts = np.bincount(which, minlength=len(rows))
            r_inten = None if inten is None else np.bincount(which, inten[out], len(rows))
            sums, counts = sums.copy(), counts.copy()
            sums[rows] -= r_sums
            counts[rows] -= r_counts
            sums[rows[counts[rows] == 0]] = 0.0  # exact zeros where every point went
            if inten_s is not None:
                inten_s = inten_s.copy()
                inten_s[rows] -= r_inten
            removed = (rows, r_sums, r_counts, r_inten)
        slots = self.map.add_groups(
            g.keys, sums, counts, inten_s, p.index, slots=slots, removed=removed, rows=values
        )
        # the surface learns each static voxel once, when it becomes established
        now = (before < self.cfg.established_sweeps) & (before + (counts > 0) >= self.cfg.established_sweeps)
        self.surface.add(self.map._sums[slots[now]] / self.map._counts[slots[now], None])
