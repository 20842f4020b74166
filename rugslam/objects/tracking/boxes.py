"""Oriented 3D boxes as arrays, and their 3D IoU / GIoU (Rezatofighi et al. 2019, in 3D).

A box array row is ``x, y, z, yaw, l, w, h``: centre (m), heading about +z (rad), length
along the heading, width, height (m), in a z-up frame. Boxes are upright (roll = pitch = 0),
so the overlap is the bird's-eye-view polygon overlap times the vertical overlap.
"""

from __future__ import annotations

import numpy as np

#: Columns of a box array.
X, Y, Z, YAW, L, W, H = range(7)


def bev_corners(boxes: np.ndarray) -> np.ndarray:
    """(N, 4, 2) counter-clockwise bird's-eye-view corners."""
    boxes = np.asarray(boxes, float).reshape(-1, 7)
    c, s = np.cos(boxes[:, YAW]), np.sin(boxes[:, YAW])
    hl, hw = boxes[:, L] / 2, boxes[:, W] / 2
    local = np.stack(
        [np.stack([hl, hw], -1), np.stack([-hl, hw], -1), np.stack([-hl, -hw], -1), np.stack([hl, -hw], -1)],
        1,
    )
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], 1)  # (N, 2, 2)
    return np.einsum("nij,nkj->nki", rot, local) + boxes[:, None, :2]


def corners_3d(boxes: np.ndarray) -> np.ndarray:
    """(N, 8, 3) corners: the four bottom ones, then the four top ones."""
    boxes = np.asarray(boxes, float).reshape(-1, 7)
    bev = bev_corners(boxes)
    z0 = (boxes[:, Z] - boxes[:, H] / 2)[:, None, None] * np.ones((1, 4, 1))
    z1 = z0 + boxes[:, H][:, None, None]
    return np.concatenate([np.concatenate([bev, z0], -1), np.concatenate([bev, z1], -1)], 1)


def _polygon_area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _clip(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part of convex polygon ``subject`` inside convex CCW ``clip``."""
    out = subject
    for k in range(len(clip)):
        if len(out) == 0:
            break
        a, b = clip[k], clip[(k + 1) % len(clip)]
        edge = b - a
        side = edge[0] * (out[:, 1] - a[1]) - edge[1] * (out[:, 0] - a[0])  # >= 0: inside
        nxt = np.roll(out, -1, axis=0)
        side_next = np.roll(side, -1)
        pts = []
        for p, q, sp, sq in zip(out, nxt, side, side_next, strict=True):
            if sp >= 0:
                pts.append(p)
            if (sp >= 0) != (sq >= 0):
                pts.append(p + (q - p) * (sp / (sp - sq)))
        out = np.array(pts).reshape(-1, 2)
    return out


def _hull_area(points: np.ndarray) -> float:
    """Area of the convex hull of a few 2D points (monotone chain)."""
    pts = sorted(map(tuple, points))

    def half(seq):
        chain: list[tuple[float, float]] = []
        for p in seq:
            while len(chain) >= 2:
                (ox, oy), (ax, ay) = chain[-2], chain[-1]
                if (ax - ox) * (p[1] - oy) - (ay - oy) * (p[0] - ox) > 0:
                    break
                chain.pop()
            chain.append(p)
        return chain[:-1]

    hull = half(pts) + half(reversed(pts))
    return _polygon_area(np.array(hull))


def _vertical_overlap(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    lo = max(a[Z] - a[H] / 2, b[Z] - b[H] / 2)
    hi = min(a[Z] + a[H] / 2, b[Z] + b[H] / 2)
    span = max(a[Z] + a[H] / 2, b[Z] + b[H] / 2) - min(a[Z] - a[H] / 2, b[Z] - b[H] / 2)
    return max(0.0, hi - lo), span


def _near(a: np.ndarray, b: np.ndarray, factor: float) -> np.ndarray:
    """Pairs whose centres are within ``factor`` times the sum of their BEV half-diagonals."""
    ra = 0.5 * np.hypot(a[:, L], a[:, W])
    rb = 0.5 * np.hypot(b[:, L], b[:, W])
    d = np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=-1)
    return d <= factor * (ra[:, None] + rb[None, :])


def iou_3d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) 3D IoU of upright oriented boxes."""
    a, b = np.asarray(a, float).reshape(-1, 7), np.asarray(b, float).reshape(-1, 7)
    out = np.zeros((len(a), len(b)))
    ca, cb = bev_corners(a), bev_corners(b)
    vol_a, vol_b = a[:, L] * a[:, W] * a[:, H], b[:, L] * b[:, W] * b[:, H]
    for i, j in zip(*np.nonzero(_near(a, b, 1.0)), strict=True):
        dz, _ = _vertical_overlap(a[i], b[j])
        if dz <= 0:
            continue
        inter = _polygon_area(_clip(ca[i], cb[j])) * dz
        out[i, j] = inter / (vol_a[i] + vol_b[j] - inter)
    return out


def giou_3d(a: np.ndarray, b: np.ndarray, far_factor: float = 4.0) -> np.ndarray:
    """(N, M) 3D generalised IoU: IoU - (V_hull - V_union) / V_hull, in [-1, 1].

    The enclosing volume is the BEV convex hull of both boxes times their joint height span.
    Pairs farther apart than ``far_factor`` times their summed half-diagonals get -1 without
    computing: their true GIoU is below -0.6 (two boxes a gap d apart score about -d/(d+size)),
    so no association threshold in use is affected.
    """
    a, b = np.asarray(a, float).reshape(-1, 7), np.asarray(b, float).reshape(-1, 7)
    out = np.full((len(a), len(b)), -1.0)
    ca, cb = bev_corners(a), bev_corners(b)
    vol_a, vol_b = a[:, L] * a[:, W] * a[:, H], b[:, L] * b[:, W] * b[:, H]
    for i, j in zip(*np.nonzero(_near(a, b, far_factor)), strict=True):
        dz, span = _vertical_overlap(a[i], b[j])
        inter = _polygon_area(_clip(ca[i], cb[j])) * dz if dz > 0 else 0.0
        union = vol_a[i] + vol_b[j] - inter
        hull = _hull_area(np.vstack([ca[i], cb[j]])) * span
        out[i, j] = inter / union - (hull - union) / hull
    return out
