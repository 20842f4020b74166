"""Shared geometry: angles, rigid transforms of points and boxes, pose interpolation, voxel keys.

One home for the small pieces every stage needs, so each is written once. Poses are 4x4
float64 ``T_parent_child`` (DESIGN.md); points are (N, 3) metres; boxes are (N, 7) rows
``x, y, z, yaw, l, w, h`` (m, rad), upright (yaw about +z).
"""

from __future__ import annotations

import math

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


def transform_boxes(boxes: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Upright boxes (N, 7) moved by a 4x4 pose: centres transformed, the pose's yaw added
    (exact when T keeps z up; detectors report boxes upright either way)."""
    out = np.array(boxes, float, copy=True).reshape(-1, 7)
    out[:, :3] = transform_points(T, out[:, :3])
    out[:, BOX_YAW] += yaw_of(T)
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


def one_per_voxel(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """Boolean mask keeping the first point (input order) of each ``voxel_m`` cube (m).

    The same mask as ``first_per_voxel(keys, 1)``, found without a stable sort: the first
    point of a voxel is the one with the smallest input index, so an unstable (introsort)
    argsort and a per-voxel minimum of the indices give it in about half the time (7 ms
    instead of 13 ms on 125k points), which the odometry pays several times a sweep.
    """
    if len(xyz) == 0:
        return np.zeros(0, bool)
    keys = voxel_keys(xyz, voxel_m)
    order = np.argsort(keys)  # unstable: ties in any order, the minimum below undoes it
    sorted_keys = keys[order]
    starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
    keep = np.zeros(len(keys), bool)
    keep[np.minimum.reduceat(order, starts)] = True
    return keep
