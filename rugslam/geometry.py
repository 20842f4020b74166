"""Shared geometry: angles, rigid transforms of points and boxes, pose interpolation, voxel keys.

One home for the small pieces every stage needs, so each is written once. Poses are 4x4
float64 ``T_parent_child`` (DESIGN.md); points are (N, 3) metres; boxes are (N, 7) rows
``x, y, z, yaw, l, w, h`` (m, rad), upright (yaw about +z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

#: Column of the heading in an (N, 7) box array.
BOX_YAW = 3

_BITS = 21  # per axis: +-2^20 voxels, e.g. +-524 km at 0.5 m
_OFFSET = 1 << (_BITS - 1)


# -- angles ------------------------------------------------------------------------------


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """rad, angles wrapped to [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def rotation_angle(R: np.ndarray) -> float:
    """rad, the angle of a rotation matrix."""
    return math.acos(float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def yaw_of(T: np.ndarray) -> float:
    """rad, the heading of a pose's x axis about +z."""
    return float(np.arctan2(T[1, 0], T[0, 0]))


# -- rigid transforms --------------------------------------------------------------------


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) float64 points ``T @ p``."""
    return np.asarray(points, dtype=np.float64)[:, :3] @ T[:3, :3].T + T[:3, 3]


def within_range(points: np.ndarray, range_m: float) -> np.ndarray:
    """The points (N, 3) m within ``range_m`` (m; inf: all) of their frame's origin."""
    if not np.isfinite(range_m):
        return points
    return points[np.einsum("ij,ij->i", points, points) <= range_m * range_m]


def transform_boxes(boxes: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Upright boxes (N, 7) moved by a 4x4 pose: centres transformed, the pose's yaw added
    (exact when T keeps z up; detectors report boxes upright either way)."""
    out = np.array(boxes, float, copy=True).reshape(-1, 7)
    out[:, :3] = transform_points(T, out[:, :3])
    out[:, BOX_YAW] += yaw_of(T)
    return out


def points_in_boxes(
    points: np.ndarray,
    boxes: np.ndarray,
    margins: np.ndarray | float,
    floor_margin_m: float,
    which: np.ndarray | None = None,
) -> np.ndarray:
    """Whether each point (M, 3) lies in its own upright box (M, 7) ``x y z yaw l w h`` (or one
    box (7,) for all), grown by its margin (m) sideways and on top and by ``floor_margin_m``
    below (a small floor margin spares the ground under an object). With ``which`` (M,) int,
    point i is tested against box ``which[i]`` of ``boxes`` (K, 7) with margin ``margins[which[i]]``
    (or the one scalar margin).

    Each box's heading and half extents are computed once per box, not per point, and then
    gathered: the same values, so the same answer, at a fraction of the cost where many points
    share few boxes."""
    points = np.asarray(points, np.float64)[:, :3]
    b = np.asarray(boxes, np.float64).reshape(-1, 7)
    margins = np.asarray(margins, np.float64)
    if margins.ndim and len(b) == 1:  # one box, a margin per point
        b = np.broadcast_to(b, (len(margins), 7))
    # per box: centre (3), cos and sin of the heading, half length and width grown by the
    # margin, the top (up from the centre) and the bottom (down from it), m
    table = np.empty((len(b), 9))
    table[:, 0:3] = b[:, 0:3]
    table[:, 3], table[:, 4] = np.cos(b[:, 3]), np.sin(b[:, 3])
    half_h = b[:, 6] / 2
    table[:, 5] = b[:, 4] / 2 + margins
    table[:, 6] = b[:, 5] / 2 + margins
    table[:, 7] = half_h + margins
    table[:, 8] = -half_h - floor_margin_m
    if which is not None:
        table = np.take(table, which, axis=0)
    rel = points - table[:, 0:3]
    c, s = table[:, 3], table[:, 4]
    along = c * rel[:, 0] + s * rel[:, 1]
    across = -s * rel[:, 0] + c * rel[:, 1]
    return (
        (np.abs(along) <= table[:, 5])
        & (np.abs(across) <= table[:, 6])
        & (rel[:, 2] <= table[:, 7])
        & (rel[:, 2] >= table[:, 8])
    )


def points_in_any_box(points: np.ndarray, boxes: np.ndarray, margin_m: float) -> np.ndarray:
    """(N,) bool: whether each point (N, 3) lies in any of the upright boxes (M, 7), each grown
    by ``margin_m`` on every side. Only the points near a box are tested against it."""
    points = np.asarray(points, np.float64)
    inside = np.zeros(len(points), bool)
    for box in np.asarray(boxes, np.float64).reshape(-1, 7):
        reach = 0.5 * math.hypot(box[4], box[5]) + margin_m
        near = np.flatnonzero(
            (np.abs(points[:, 0] - box[0]) <= reach) & (np.abs(points[:, 1] - box[1]) <= reach)
        )
        inside[near[points_in_boxes(points[near], box, margin_m, margin_m)]] = True
    return inside


def interpolate_pose(T_a: np.ndarray, T_b: np.ndarray, alpha: float) -> np.ndarray:
    """Pose between ``T_a`` (alpha 0) and ``T_b`` (alpha 1): Slerp rotation, linear translation."""
    dR = T_a[:3, :3].T @ T_b[:3, :3]
    T = np.eye(4)
    if rotation_angle(dR) > 1e-12:
        w = Rotation.from_matrix(dR).as_rotvec()
        T[:3, :3] = T_a[:3, :3] @ Rotation.from_rotvec(alpha * w).as_matrix()
    else:
        T[:3, :3] = T_a[:3, :3]
    T[:3, 3] = (1 - alpha) * T_a[:3, 3] + alpha * T_b[:3, 3]
    return T


# -- voxels ------------------------------------------------------------------------------


def voxel_keys(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One int64 hash per point: its voxel's integer coordinates packed 21 bits an axis."""
    ijk = np.floor(points / voxel_m).astype(np.int64) + _OFFSET
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


def first_per_voxel(keys: np.ndarray, limit: int) -> np.ndarray:
    """Boolean mask keeping, in each voxel, the first ``limit`` points in input order."""
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
    group_start = np.repeat(starts, np.diff(np.r_[starts, len(keys)]))
    keep = np.zeros(len(keys), bool)
    keep[order] = (np.arange(len(keys)) - group_start) < limit
    return keep


@dataclass
class VoxelSort:
    """Points sorted by voxel, and within a voxel by input index (see :func:`sort_by_voxel`)."""

    order: np.ndarray  # (N,) int64 input indices, sorted
    local: np.ndarray  # (N,) int64 voxel key of each sorted point, local to the points' box
    low: np.ndarray  # (3,) int64 the box's lowest voxel coordinates
    extent: np.ndarray  # (3,) int64 voxels of the box per axis

    def first(self) -> np.ndarray:
        """(N,) bool over the sorted points: the first (lowest input index) of its voxel."""
        first = np.empty(len(self.local), bool)
        first[:1] = True
        np.not_equal(self.local[1:], self.local[:-1], out=first[1:])
        return first


def sort_by_voxel(points: np.ndarray, voxel_m: float) -> VoxelSort:
    """Sort (N, 3) points (N > 0) by their ``voxel_m`` voxel, ties in input order.

    Why not ``np.argsort`` of the keys: numpy's plain ``sort`` of int64 is SIMD-vectorised and
    some 2-3x faster than ``argsort``, so each point's voxel is packed as a key local to the
    points' bounding box (a few tens of bits) with the point's index in the low bits, and that
    one array is sorted; the order and the sorted keys are read back out of it. The voxel
    coordinates are computed per axis on contiguous rows (the (N, 3) array's columns are
    strided, which costs numpy 5x).
    """
    pts = np.asarray(points, np.float64)
    n = len(pts)
    # floor(points / voxel_m) exactly as voxel_keys computes it, as (3, N) rows
    scaled = np.divide(pts[:, :3].T, voxel_m, order="C")
    ijk = np.floor(scaled, out=scaled)
    low, high = ijk.min(axis=1), ijk.max(axis=1)
    lo, ext = low.astype(np.int64), (high - low).astype(np.int64) + 1
    index_bits = max(int(n - 1).bit_length(), 1)
    local_bits = (int(ext[0]) * int(ext[1]) * int(ext[2]) - 1).bit_length()  # Python ints: no overflow
    if local_bits <= 52:
        # the local key in float64, in place: every term is an integer below 2^53, so exact,
        # and one conversion of the (N,) keys instead of the (3, N) coordinates
        ijk -= low[:, None]
        local_f = np.multiply(ijk[0], float(ext[1]))
        local_f += ijk[1]
        local_f *= float(ext[2])
        local_f += ijk[2]
        local = local_f.astype(np.int64)
    else:
        ijk = ijk.astype(np.int64)
        local = ijk[0] - lo[0]
        local *= ext[1]
        local += ijk[1] - lo[1]
        local *= ext[2]
        local += ijk[2] - lo[2]
    if local_bits + index_bits <= 62:
        packed = (local << index_bits) | np.arange(n, dtype=np.int64)
        packed.sort()
        return VoxelSort(packed & ((1 << index_bits) - 1), packed >> index_bits, lo, ext)
    order = np.argsort(local, kind="stable")  # points spanning an enormous box: the plain argsort
    return VoxelSort(order, local[order], lo, ext)


def one_per_voxel(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """Boolean mask keeping the first point (input order) of each ``voxel_m`` cube (m).

    The same mask as ``first_per_voxel(voxel_keys(xyz, voxel_m), 1)``, from one plain sort
    (:func:`sort_by_voxel`) instead of an argsort: the odometry pays it several times a sweep.
    """
    keep = np.zeros(len(xyz), bool)
    if len(xyz):
        s = sort_by_voxel(xyz, voxel_m)
        keep[s.order[s.first()]] = True
    return keep
