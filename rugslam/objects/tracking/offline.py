"""Offline post-processing of a finished track file: short gaps filled by interpolation.

Not an online tracker's output: filling frame f needs the track's next measured frame, so it is
only for whole recordings at rest (``rugslam track kitti --offline-gap-frames N``), never for
``rugslam map``, whose tracks are reported as each sweep arrives.

A track reported in frames f0 and f1 (f1 - f0 - 1 missing frames in between, at most
``max_gap_frames``) is reported in the frames between as well, each field linear in time between
its two values: image box (px), 3D centre and size (m), heading (rad, along the shorter way
round), velocity (m/s), score (the lower of the two ends, so a threshold on scores does not keep
an interpolated row whose ends it would drop). Linear interpolation of boxes across short
occlusions is the usual KITTI / MOT offline practice; it adds no identity, it only keeps one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rugslam.geometry import wrap_angle
from rugslam.types import TrackReport

YAW = 3  # column of the heading in a track's (x, y, z, yaw, l, w, h) box


def _frame_rows(reports: Sequence[TrackReport]) -> dict[int, list[tuple[int, int]]]:
    """Per track id, its (frame, row) occurrences in frame order."""
    rows: dict[int, list[tuple[int, int]]] = {}
    for f, rep in enumerate(reports):
        for k, i in enumerate(rep.ids.tolist()):
            rows.setdefault(int(i), []).append((f, k))
    return rows


def fill_gaps(reports: Sequence[TrackReport], max_gap_frames: int) -> list[TrackReport]:
    """The reports with each track's gaps of at most ``max_gap_frames`` frames filled (see module doc).

    ``reports`` are one sequence's frames in order, one report per frame; ids are unique per
    track. ``max_gap_frames`` 0 returns the reports unchanged.
    """
    if max_gap_frames < 0:
        raise ValueError(f"max_gap_frames must be >= 0, got {max_gap_frames}")
    out = list(reports)
    if max_gap_frames == 0:
        return out
    added: dict[int, list[tuple[TrackReport, int, TrackReport, int, float]]] = {}
    for track_rows in _frame_rows(reports).values():
        for (f0, k0), (f1, k1) in zip(track_rows[:-1], track_rows[1:], strict=True):
            if 1 < f1 - f0 <= max_gap_frames + 1:
                for f in range(f0 + 1, f1):
                    added.setdefault(f, []).append((reports[f0], k0, reports[f1], k1, (f - f0) / (f1 - f0)))
    for f, items in added.items():
        out[f] = _with_rows(reports[f], items)
    return out


def _lerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    return a + (b - a) * w.reshape(-1, *([1] * (a.ndim - 1)))


def _with_rows(
    rep: TrackReport, items: list[tuple[TrackReport, int, TrackReport, int, float]]
) -> TrackReport:
    """``rep`` plus one interpolated row per (report0, row0, report1, row1, weight of report1)."""
    w = np.array([it[4] for it in items])

    def ends(field: str) -> tuple[np.ndarray, np.ndarray]:
        a = np.array([getattr(r0, field)[k0] for r0, k0, _, _, _ in items], float)
        b = np.array([getattr(r1, field)[k1] for _, _, r1, k1, _ in items], float)
        return a, b

    b0, b1 = ends("boxes")
    boxes = _lerp(b0, b1, w)
    boxes[:, YAW] = wrap_angle(b0[:, YAW] + wrap_angle(b1[:, YAW] - b0[:, YAW]) * w)
    s0, s1 = ends("scores")
    c0, _ = ends("classes")
    ids = np.array([r0.ids[k0] for r0, k0, _, _, _ in items], np.int64)
    coasting = None if rep.coasting is None else np.concatenate([rep.coasting, np.zeros(len(items), bool)])
    return TrackReport(
        rep.stamp_ns,
        np.concatenate([rep.ids, ids]),
        np.vstack([rep.boxes.reshape(-1, 7), boxes]),
        np.vstack([rep.velocities.reshape(-1, 3), _lerp(*ends("velocities"), w)]),
        np.concatenate([rep.scores, np.minimum(s0, s1)]),
        np.concatenate([rep.classes, c0.astype(rep.classes.dtype)]),
        np.vstack([rep.box2d.reshape(-1, 4), _lerp(*ends("box2d"), w)]),
        coasting,
    )
