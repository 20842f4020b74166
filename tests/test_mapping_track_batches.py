"""TrackBoxes.boxes_of (several tracks' boxes in one pass) gives, to the bit, what the one-track
computation with np.interp per column gives: the mapper's outputs must not move with the batching."""

from __future__ import annotations

import numpy as np

from rugslam.mapping.track_boxes import BoxSettings, TrackBoxes, TrackHistory
from rugslam.types import NS_PER_S


def reference(boxes: TrackBoxes, h: TrackHistory, t_ns: np.ndarray):
    """The one-track boxes as the mapper computed them before the batching (np.interp per column)."""
    s = boxes.s
    stamps, b, vel, std = h.arrays()
    rel = (t_ns - stamps[0]).astype(np.float64) / NS_PER_S
    srel = (stamps - stamps[0]).astype(np.float64) / NS_PER_S
    out = np.empty((len(t_ns), 7))
    for a in range(4):
        out[:, a] = np.interp(rel, srel, b[:, a])
    later = np.minimum(np.searchsorted(srel, rel), len(srel) - 1)
    out[:, 4:7] = b[later, 4:7]
    margin = s.box_margin_m + s.position_std_k * std[later]
    valid = np.ones(len(t_ns), bool)
    before, after = rel < 0, rel > srel[-1]
    back_s, fwd_s = boxes.horizons(h)
    if before.any():
        dt = -rel[before]
        out[before, :3] = b[0, :3] - vel[0] * dt[:, None]
        margin[before] += s.extrapolation_growth_mps * dt
        valid[before] = dt <= back_s
    if after.any():
        dt = rel[after] - srel[-1]
        out[after, :3] = boxes._forward(h, b[-1], vel[-1], t_ns[after], dt)
        margin[after] += s.extrapolation_growth_mps * dt
        valid[after] = dt <= fwd_s
    if h.span_only:
        valid &= ~(before | after)
        margin += s.extrapolation_growth_mps * np.maximum(np.minimum(rel, srel[-1] - rel), 0.0)
    return out, margin, valid


def history(rng: np.random.Generator, track_id: int, reports: int, span_only: bool = False) -> TrackHistory:
    h = TrackHistory(track_id, 30, span_only=span_only)
    t = int(10e9) + np.cumsum(rng.integers(50_000_000, 300_000_000, reports))
    for k in range(reports):
        h.stamps.append(int(t[k]))
        h.boxes.append(np.r_[rng.normal(0, 5, 3), rng.uniform(-4, 4), rng.uniform(0.3, 2.0, 3)])
        h.velocities.append(rng.normal(0, 1, 3))
        h.stds.append(float(rng.uniform(0, 0.3)))
    if rng.random() < 0.5:  # a predicted future from its last report
        h.future_present_ns, h.future_step_ns = h.stamps[-1], 100_000_000
        h.future = rng.normal(0, 5, (12, 3))
    return h


def test_batched_boxes_equal_the_one_track_computation():
    rng = np.random.default_rng(7)
    boxes = TrackBoxes(BoxSettings(position_std_k=2.0, extrapolation_growth_mps=0.5))
    for _ in range(30):
        hs = [history(rng, i, int(rng.integers(1, 12)), span_only=rng.random() < 0.2) for i in range(5)]
        queries = []
        for h in hs:  # instants before, between, on and after the reports, some beyond the horizons
            lo, hi = h.stamps[0] - int(3e9), h.stamps[-1] + int(3e9)
            t = np.sort(np.r_[rng.integers(lo, hi, int(rng.integers(0, 30))), h.stamps[::2]])
            queries.append(t.astype(np.int64))
        starts = np.concatenate([[0], np.cumsum([len(q) for q in queries])])
        got = boxes.boxes_of(hs, starts, np.concatenate(queries))
        for i, (h, t) in enumerate(zip(hs, queries, strict=True)):
            want = reference(boxes, h, t)
            for g, w in zip(got, want, strict=True):
                assert np.array_equal(g[starts[i] : starts[i + 1]], w), (i, h.span_only, len(h.stamps))
            assert all(np.array_equal(a, b) for a, b in zip(boxes.boxes_at(h, t), want, strict=True))
