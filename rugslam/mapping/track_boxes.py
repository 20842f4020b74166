"""Tracked objects' boxes at any instant: interpolated between sweeps, extrapolated a short horizon.

A tracker reports each confirmed track once per sweep (``TrackedObject``: box and velocity in
``map``). To remove an object's points at each point's own time, the box is needed between
and beyond those reports:

- between two reports of a track: the centre and heading interpolated linearly (the tracker
  coasted or the detector missed in between), the size of the later report;
- before its first report: the track was tentative (the paper confirms after 3 frames) or
  unseen; its box is extrapolated backwards with the first velocity for ``backward_horizon_s``,
  which is what cleans the tentative frames retroactively;
- after its last report (a miss, or the track died): its predicted future (a ``Futures`` record
  of the prediction stage, when given) or else constant velocity, for ``forward_horizon_s``;
- every box is grown by ``box_margin_m`` plus ``position_std_k`` times the track's position
  std when the record carries one (attribute ``position_std_m``), plus
  ``extrapolation_growth_mps`` per second of extrapolation (the prediction's error grows).

A track that moves (its reports left ``stationary_travel_m`` of its first, or their median speed
reaches ``mover_min_speed_mps``) may reach further in time: ``mover_backward_horizon_s`` /
``mover_forward_horizon_s`` where set. Why apart: a walker's path extrapolates well for
seconds, while most tracks that never moved are false ones on trunks and posts, whose longer
boxes would only take static points.

A *bridge* (``span_only``, :mod:`rugslam.mapping.track_links`: one actor's lost track and the
new track that found it again) has boxes only between its two reports, grown like an
extrapolation by the time to the nearer report (its path in between is a guess).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from rugslam.config import MappingConfig, default
from rugslam.mapping.static_map import points_in_boxes
from rugslam.types import NS_PER_S, Futures, TrackedObject

__all__ = ["BoxSettings", "TrackBoxes", "TrackHistory", "points_in_boxes"]


@dataclass
class BoxSettings:
    """How far boxes reach in time and space (see the module doc); all from MappingConfig."""

    box_margin_m: float = default(MappingConfig, "box_margin_m")
    floor_margin_m: float = default(MappingConfig, "floor_margin_m")
    position_std_k: float = default(MappingConfig, "position_std_k")
    backward_horizon_s: float = default(MappingConfig, "backward_horizon_s")
    forward_horizon_s: float = default(MappingConfig, "forward_horizon_s")
    extrapolation_growth_mps: float = default(MappingConfig, "extrapolation_growth_mps")
    remove_stationary: bool = default(MappingConfig, "remove_stationary")
    stationary_travel_m: float = default(MappingConfig, "stationary_travel_m")
    mover_backward_horizon_s: float | None = default(MappingConfig, "mover_backward_horizon_s")
    mover_forward_horizon_s: float | None = default(MappingConfig, "mover_forward_horizon_s")
    mover_min_speed_mps: float = default(MappingConfig, "mover_min_speed_mps")

    @property
    def longest_s(self) -> tuple[float, float]:
        """s, the longest backward and forward horizons of any track."""
        back = max(self.backward_horizon_s, self.mover_backward_horizon_s or 0.0)
        return back, max(self.forward_horizon_s, self.mover_forward_horizon_s or 0.0)


@dataclass
class TrackHistory:
    """One track's reports, oldest first."""

    track_id: int
    class_id: int
    stamps: list[int] = field(default_factory=list)  # ns
    boxes: list[np.ndarray] = field(default_factory=list)  # (7,) x y z yaw l w h in map
    velocities: list[np.ndarray] = field(default_factory=list)  # (3,) m/s
    stds: list[float] = field(default_factory=list)  # m, 0 when not given
    future_present_ns: int | None = None
    future_step_ns: int = 0
    future: np.ndarray | None = None  # (F, 3) m: centre at present + (k + 1) * step
    span_only: bool = False  # a bridge: boxes between its first and last report only
    _arrays: tuple[np.ndarray, ...] | None = field(default=None, repr=False, compare=False)
    # (reports, (back_s, fwd_s)): TrackBoxes.horizons as of that many reports (asked twice per
    # sweep for each candidate track; it changes only with a new report)
    _horizons: tuple[int, tuple[float, float]] | None = field(default=None, repr=False, compare=False)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """stamps (K,) ns, boxes (K, 7) with unwrapped headings, velocities (K, 3), stds (K,);
        built once per new report (the mapper asks several times a sweep)."""
        return self._cached()[:4]

    def stamps_s(self) -> np.ndarray:
        """(K,) s, each report's time after the first (float64), built with :meth:`arrays`."""
        return self._cached()[4]

    def _cached(self) -> tuple[np.ndarray, ...]:
        if self._arrays is None or len(self._arrays[0]) != len(self.stamps):
            b = np.array(self.boxes)
            b[:, 3] = np.unwrap(b[:, 3])  # so that interpolated headings do not spin
            stamps, vel = np.array(self.stamps, np.int64), np.array(self.velocities)
            srel = (stamps - stamps[0]).astype(np.float64) / NS_PER_S
            self._arrays = (stamps, b, vel, np.array(self.stds), srel)
        return self._arrays

    def travel_m(self) -> float:
        """m, the largest distance of a reported centre from the first one."""
        c = self.arrays()[1][:, :3]
        return float(np.max(np.linalg.norm(c - c[0], axis=1)))


class TrackBoxes:
    """Histories of every track seen, and their boxes at given instants."""

    def __init__(self, settings: BoxSettings) -> None:
        self.s = settings
        self.tracks: dict[int, TrackHistory] = {}

    def update(self, tracks: Sequence[TrackedObject], futures: Futures | None = None) -> list[TrackHistory]:
        """Add one sweep's reports (and predicted futures); returns the tracks seen for the first time."""
        born = []
        for t in tracks:
            h = self.tracks.get(t.track_id)
            if h is None:
                h = self.tracks[t.track_id] = TrackHistory(t.track_id, t.class_id)
                born.append(h)
            if h.stamps and t.stamp_ns <= h.stamps[-1]:
                continue  # a repeated report of the same instant
            centre, size = np.asarray(t.box.center, float), np.asarray(t.box.size, float)
            box = np.concatenate([centre, [t.box.yaw], size])
            std = getattr(t, "position_std_m", None)
            h.stamps.append(int(t.stamp_ns))
            h.boxes.append(box)
            h.velocities.append(np.asarray(t.velocity, float).reshape(3))
            h.stds.append(float(std) if std is not None else 0.0)
            h.class_id = t.class_id
        if futures is not None and len(futures.track_ids):
            present = max((int(t.stamp_ns) for t in tracks), default=None)
            for i, tid in enumerate(np.asarray(futures.track_ids).tolist()):
                h = self.tracks.get(int(tid))
                if h is None or present is None:
                    continue
                f = np.asarray(futures.selected[i], float)
                if f.shape[1] == 2:  # a 2D prediction keeps the last height
                    f = np.column_stack([f, np.full(len(f), h.boxes[-1][2])])
                h.future_present_ns, h.future_step_ns, h.future = present, int(futures.step_ns), f[:, :3]
        return born

    def prune(self, before_ns: int) -> None:
        """Forget tracks whose boxes cannot reach instants after ``before_ns``."""
        horizon = int(self.s.longest_s[1] * NS_PER_S)
        gone = [k for k, h in self.tracks.items() if h.stamps[-1] + horizon < before_ns]
        for k in gone:
            del self.tracks[k]

    def candidates(self, t0_ns: int, t1_ns: int) -> list[TrackHistory]:
        """Tracks whose boxes may exist in [t0_ns, t1_ns]."""
        back, fwd = (int(x * NS_PER_S) for x in self.s.longest_s)
        out = []
        for h in self.tracks.values():
            if h.stamps[0] - back > t1_ns or h.stamps[-1] + fwd < t0_ns:
                continue
            if not self.s.remove_stationary and h.travel_m() < self.s.stationary_travel_m:
                continue  # a parked object is kept when asked (see MappingConfig.remove_stationary)
            out.append(h)
        return out

    def boxes_at(self, h: TrackHistory, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Boxes (M, 7) of track ``h`` at instants ``t_ns`` (M,), their margins (M,) m, and
        whether the track has a box then (M,) (outside its horizons it has none)."""
        t_ns = np.asarray(t_ns, np.int64)
        return self.boxes_of([h], np.array([0, len(t_ns)]), t_ns)

    def boxes_of(
        self, hs: Sequence[TrackHistory], starts: np.ndarray, t_ns: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`boxes_at` of several tracks in one pass: track ``hs[i]`` at the instants
        ``t_ns[starts[i]:starts[i + 1]]`` (``starts`` (K + 1,) ascending, from 0 to M); boxes
        (M, 7), margins (M,) m, valid (M,) as :meth:`boxes_at` gives them one track at a time.

        Why: the mapper asks for some ten tracks' boxes twice a sweep, and one track's call is
        some 40 numpy calls on a few elements; here the calls are per batch, a few per track.
        The centre and heading are interpolated with np.interp's own formula (``fp[j]`` at a
        report, else ``slope * (x - xp[j]) + fp[j]``, ``fp[0]`` / ``fp[-1]`` outside), so the
        values are np.interp's to the bit."""
        t_ns = np.asarray(t_ns, np.int64)
        starts = np.asarray(starts, np.int64)
        cached = [h._cached() for h in hs]
        n = np.array([len(c[0]) for c in cached], np.int64)
        off = np.concatenate([[0], np.cumsum(n)])  # track i's reports: rows off[i]:off[i + 1]
        boxes = np.concatenate([c[1] for c in cached])
        vel = np.concatenate([c[2] for c in cached])
        std = np.concatenate([c[3] for c in cached])
        srel = np.concatenate([c[4] for c in cached])
        track = np.repeat(np.arange(len(hs)), np.diff(starts))  # each instant's track
        first, last = off[:-1][track], off[1:][track] - 1  # its first and last report's row
        rel = (t_ns - np.array([c[0][0] for c in cached], np.int64)[track]).astype(np.float64) / NS_PER_S
        j = np.empty(len(t_ns), np.int64)  # the last report at or before each instant (first - 1: none)
        later = np.empty(len(t_ns), np.int64)  # the first report at or after it (clamped to the last)
        for i, c in enumerate(cached):
            q = slice(starts[i], starts[i + 1])
            j[q] = np.searchsorted(c[4], rel[q], side="right") - 1 + off[i]
            later[q] = np.minimum(np.searchsorted(c[4], rel[q]), n[i] - 1) + off[i]
        out = np.empty((len(t_ns), 7))
        # centre and (unwrapped) heading, linearly between reports (np.interp's formula, see above)
        lo = np.clip(j, first, np.maximum(last - 1, first))
        hi = np.minimum(lo + 1, last)
        with np.errstate(divide="ignore", invalid="ignore"):  # one-report tracks: replaced below
            slope = (boxes[hi, :4] - boxes[lo, :4]) / (srel[hi] - srel[lo])[:, None]
        out[:, :4] = slope * (rel - srel[lo])[:, None] + boxes[lo, :4]
        on = (j >= first) & (srel[np.maximum(j, first)] == rel)  # at a report: its own value
        out[on, :4] = boxes[j[on], :4]
        out[rel < 0, :4] = boxes[first[rel < 0], :4]
        past = rel >= srel[last]
        out[past, :4] = boxes[last[past], :4]
        out[:, 4:7] = boxes[later, 4:7]
        margin = self.s.box_margin_m + self.s.position_std_k * std[later]
        valid = np.ones(len(t_ns), bool)
        before, after = rel < 0, rel > srel[last]
        back_s, fwd_s = np.array([self.horizons(h) for h in hs]).reshape(-1, 2).T
        if before.any():  # (most calls have instants on one side only, or none)
            dt_before = -rel[before]
            out[before, :3] = boxes[first[before], :3] - vel[first[before]] * dt_before[:, None]
            margin[before] += self.s.extrapolation_growth_mps * dt_before
            valid[before] = dt_before <= back_s[track[before]]
        if after.any():
            dt_after = rel[after] - srel[last[after]]
            where = np.flatnonzero(after)
            for i in np.unique(track[after]).tolist():  # each track's own future
                k = track[where] == i
                end = off[i + 1] - 1
                out[where[k], :3] = self._forward(hs[i], boxes[end], vel[end], t_ns[where[k]], dt_after[k])
            margin[after] += self.s.extrapolation_growth_mps * dt_after
            valid[after] = dt_after <= fwd_s[track[after]]
        span = np.array([h.span_only for h in hs], bool)[track]
        if span.any():
            valid &= ~(span & (before | after))
            gap = np.maximum(np.minimum(rel[span], srel[last[span]] - rel[span]), 0.0)
            margin[span] += self.s.extrapolation_growth_mps * gap
        return out, margin, valid

    def moved(self, h: TrackHistory) -> bool:
        """Whether track ``h`` is a mover: it left ``stationary_travel_m`` of its first report, or
        its reported speeds' median reaches ``mover_min_speed_mps`` (a track just born has not
        travelled yet, but its velocity, estimated over its tentative frames, says so)."""
        if h.travel_m() >= self.s.stationary_travel_m:
            return True
        speed = np.linalg.norm(h.arrays()[2][:, :2], axis=1)
        return bool(np.median(speed) >= self.s.mover_min_speed_mps)

    def horizons(self, h: TrackHistory) -> tuple[float, float]:
        """s, how far back and forward track ``h``'s box reaches (longer for a track that moved)."""
        if h._horizons is not None and h._horizons[0] == len(h.stamps):
            return h._horizons[1]
        s = self.s
        back, fwd = s.backward_horizon_s, s.forward_horizon_s
        mb, mf = s.mover_backward_horizon_s, s.mover_forward_horizon_s
        if (mb is not None or mf is not None) and self.moved(h):
            back, fwd = (back if mb is None else mb), (fwd if mf is None else mf)
        h._horizons = (len(h.stamps), (back, fwd))
        return back, fwd

    @staticmethod
    def _forward(
        h: TrackHistory, last: np.ndarray, v: np.ndarray, t_ns: np.ndarray, dt: np.ndarray
    ) -> np.ndarray:
        """Centres after the last report: the predicted future where it covers, else constant velocity."""
        cv = last[:3] + v * dt[:, None]
        if h.future is None or h.future_present_ns is None or h.future_step_ns <= 0:
            return cv
        f_t = h.future_present_ns + h.future_step_ns * np.arange(1, len(h.future) + 1)
        ft = np.concatenate([[h.future_present_ns], f_t]).astype(np.float64)
        fc = np.concatenate([last[None, :3], h.future])
        inside = (t_ns >= ft[0]) & (t_ns <= ft[-1])
        for a in range(3):
            cv[inside, a] = np.interp(t_ns[inside].astype(np.float64), ft, fc[:, a])
        return cv
