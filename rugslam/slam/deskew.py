"""Motion compensation of a lidar sweep: every point to the lidar frame at the sweep START.

A spinning lidar takes a sweep over its period (0.1 s at 10 Hz) while the robot moves, so each
point is measured in the lidar frame of its own instant. Given the lidar's motion over the sweep,
``T_start_t`` (the pose at time t in the frame at the sweep's start, ``Sweep.stamp_ns``), a point
``p`` measured at t is ``T_start_t @ p`` in the start frame. The start is the reference because
the sweep's stamp is its start (DESIGN.md), so the deskewed sweep and its pose share one stamp.

The motion comes as poses at a few instants (e.g. IMU-rate propagation, ``imu_motion``) or from
a constant-velocity model; between instants rotation is interpolated with Slerp and translation
linearly, vectorised over all points. Without a per-point ``time`` field, times are recovered
from each point's azimuth (column angle) with a warning.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from rugslam.errors import RugslamError
from rugslam.factors.imu import hold_segments
from rugslam.types import ImuSamples, Sweep


class DeskewError(RugslamError):
    """A sweep or a motion that cannot be deskewed."""


class NoPointTimeWarning(UserWarning):
    """The sweep has no per-point time; column-angle timing is used instead."""


@dataclass(frozen=True)
class SweepMotion:
    """The lidar's poses over a sweep, in the frame at the sweep's start.

    ``times_s`` increase, seconds after the sweep start; ``T_start_t`` are (K, 4, 4) poses.
    Outside the sampled span the nearest pose holds.
    """

    times_s: np.ndarray
    T_start_t: np.ndarray

    def __post_init__(self) -> None:
        if len(self.times_s) < 2 or len(self.times_s) != len(self.T_start_t):
            raise DeskewError("a sweep motion needs at least two timed poses")
        if np.any(np.diff(self.times_s) <= 0):
            raise DeskewError("sweep motion times must increase")

    @staticmethod
    def constant_velocity(T_start_end: np.ndarray, duration_s: float, steps: int = 10) -> SweepMotion:
        """Constant twist from the start to ``T_start_end`` (e.g. the last sweep's motion), at
        ``steps`` + 1 instants; it extends linearly to points stamped past ``duration_s``."""
        if duration_s <= 0:
            raise DeskewError(f"sweep duration must be positive, got {duration_s} s")
        xi = gtsam.Pose3.Logmap(gtsam.Pose3(np.asarray(T_start_end, dtype=np.float64)))
        # a little past the end: point times may overrun the nominal period slightly
        times = np.linspace(0.0, 1.2 * duration_s, steps + 1)
        poses = np.stack([gtsam.Pose3.Expmap(xi * (t / duration_s)).matrix() for t in times])
        return SweepMotion(times, poses)

    def apply(self, points: np.ndarray, times_s: np.ndarray) -> np.ndarray:
        """``T_start_t @ p`` for each point p (N, 3) and its time t (s), interpolated.

        Slerp written out in numpy: between instants k and k+1 the rotation is
        R_k Exp(alpha w_k) with w_k = Log(R_k^T R_k+1) = angle_k * a_k, and by Rodrigues
        R_k Exp(theta a) = R_k + sin(theta) R_k [a]x + (1 - cos(theta)) R_k [a]x^2. So per
        interval the points go through one (9, 3) x (3, n) product with those three matrices,
        and only the two scalars vary per point; translation is interpolated linearly. The
        products and sums run over coordinate rows (3, n), each contiguous: on (n, 3) columns
        numpy's strided loops took twice as long or more for the same numbers, bit for bit
        (the "deskew apply" row of ``tools/profile_pipeline.py``). (scipy's Slerp object is some
        20 times slower on a sweep's 100k points; a per-point gather of 3x3 matrices some 10 times.)
        """
        points = np.asarray(points, dtype=np.float64)
        t = np.asarray(times_s, dtype=np.float64)
        # the points of each interval together: a spinning lidar's points come in time order,
        # so the intervals are slices found by K searches; other sensors are sorted first
        order = None if np.all(t[1:] >= t[:-1]) else np.argsort(t, kind="stable")
        if order is not None:
            t, points = t[order], points[order]
        knots = self.times_s
        # interval j holds knots[j] <= t < knots[j+1]; the first and last take what lies outside
        bounds = np.r_[0, np.searchsorted(t, knots[1:-1], side="left"), len(t)]
        R = self.T_start_t[:, :3, :3]
        p = self.T_start_t[:, :3, 3]
        steps = Rotation.from_matrix(np.swapaxes(R[:-1], 1, 2) @ R[1:]).as_rotvec()  # (K-1, 3)
        angle_k = np.linalg.norm(steps, axis=1)
        axis_k = steps / np.where(angle_k > 0, angle_k, 1.0)[:, None]
        columns = points.T  # (3, N)
        out = np.empty((3, len(points)))
        for j in np.flatnonzero(np.diff(bounds)):
            lo, hi = bounds[j], bounds[j + 1]
            a = axis_k[j]
            skew = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            basis = np.concatenate([R[j], R[j] @ skew, R[j] @ skew @ skew])  # (9, 3)
            q = basis @ columns[:, lo:hi]  # (9, n): R p, R [a]x p, R [a]x^2 p
            # the nearest pose holds outside the sampled span
            w = np.clip((t[lo:hi] - knots[j]) / (knots[j + 1] - knots[j]), 0.0, 1.0)
            theta = w * angle_k[j]
            sin, one_minus_cos = np.sin(theta), 1.0 - np.cos(theta)
            step = p[j + 1] - p[j]
            for axis in range(3):
                moved = out[axis, lo:hi]
                moved[:] = q[axis]
                moved += sin * q[3 + axis]
                moved += one_minus_cos * q[6 + axis]
                moved += p[j, axis]
                moved += w * step[axis]
        out = np.ascontiguousarray(out.T)
        if order is not None:
            unsorted = np.empty_like(out)
            unsorted[order] = out
            out = unsorted
        return out


def deskew_points(points: np.ndarray, times_s: np.ndarray, motion: SweepMotion) -> np.ndarray:
    """(N, 3) points measured at ``times_s`` (s after the sweep start), in the start frame."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) != len(times_s):
        raise DeskewError(f"{len(points)} points but {len(times_s)} point times")
    if len(points) == 0:
        return points.reshape(0, 3)
    return motion.apply(points[:, :3], times_s)


def column_times(xyz: np.ndarray, period_s: float, clockwise: bool = True) -> np.ndarray:
    """s after the sweep start, from each point's azimuth.

    The head spins at a constant rate from the first point's azimuth; most spinning lidars
    (Velodyne, Ouster, Hesai) turn clockwise seen from above, i.e. towards negative azimuth.
    """
    azimuth = np.arctan2(xyz[:, 1], xyz[:, 0])
    swept = (azimuth[0] - azimuth) if clockwise else (azimuth - azimuth[0])
    return np.mod(swept, 2.0 * math.pi) / (2.0 * math.pi) * period_s


def covers_full_circle(xyz: np.ndarray, bins: int = 36, share: float = 0.75) -> bool:
    """Whether a sweep's azimuths fill at least ``share`` of ``bins`` equal sectors: what a
    spinning lidar sees (a solid-state or Livox-style sensor sees a sector of 70-120 degrees)."""
    if len(xyz) == 0:
        return False
    sector = np.floor((np.arctan2(xyz[:, 1], xyz[:, 0]) + math.pi) / (2 * math.pi) * bins).astype(int)
    return len(np.unique(np.clip(sector, 0, bins - 1))) >= share * bins


def beam_share(xyz: np.ndarray, beams: int = 128) -> float:
    """Share (0..1) of points whose elevation falls in the ``beams`` most populated 0.1-degree
    bins: near 1 for a spinning lidar's discrete beams (0.63 for KITTI's HDL-64E, whose beams
    spread with range), low for a non-repetitive pattern (0.40 for the real Livox-style set)."""
    r = np.linalg.norm(xyz, axis=1)
    ok = r > 0
    if not ok.any():
        return 0.0
    elevation = np.degrees(np.arcsin(np.clip(xyz[ok, 2] / r[ok], -1.0, 1.0)))
    counts = np.bincount(np.floor((elevation + 90.0) * 10.0).astype(int).clip(0, 1800))
    return float(np.sort(counts)[::-1][:beams].sum() / counts.sum())


def looks_spinning(sweep: Sweep) -> bool:
    """Whether column-angle timing fits the sensor: a ring field, or beams over the full circle."""
    if sweep.ring is not None:
        return True
    xyz = np.asarray(sweep.xyz, dtype=np.float64)
    xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
    return covers_full_circle(xyz) and beam_share(xyz) > 0.5


def point_times(sweep: Sweep, period_s: float) -> np.ndarray:
    """Per-point times (s after the start): the sweep's own, else from the column angle."""
    if sweep.time is not None:
        return np.asarray(sweep.time, dtype=np.float64)
    warnings.warn(
        "sweep has no per-point time field: timing points by their column angle",
        NoPointTimeWarning,
        stacklevel=2,
    )
    return column_times(sweep.xyz, period_s)


def deskew_sweep(sweep: Sweep, motion: SweepMotion, period_s: float = 0.1) -> np.ndarray:
    """The sweep's points in the lidar frame at its start (``sweep.stamp_ns``)."""
    return deskew_points(sweep.xyz, point_times(sweep, period_s), motion)


def imu_motion(
    imu: ImuSamples,
    start_ns: int,
    end_ns: int,
    params: gtsam.PreintegrationCombinedParams,
    R_map_start: np.ndarray,
    v_map_start: np.ndarray,
    bias: gtsam.imuBias.ConstantBias | None = None,
) -> SweepMotion:
    """The body's motion over [start, end] by IMU propagation, at every IMU sample.

    Needs the attitude (gravity's direction) and velocity at the start, as the odometry loop
    knows them from its last state. The poses are the IMU's: conjugate them with the extrinsic
    (``T_lidar_imu T_start_t T_imu_lidar``) for the lidar's, as the odometry does. (GTSAM's
    ``body_P_sensor`` would do it inside, but omits the angular-acceleration lever-arm term:
    see rugslam.slam.graph.)
    """
    pim = gtsam.PreintegratedCombinedMeasurements(params, bias or gtsam.imuBias.ConstantBias())
    start = gtsam.NavState(
        gtsam.Pose3(gtsam.Rot3(np.asarray(R_map_start)), np.zeros(3)), np.asarray(v_map_start)
    )
    inv_start = start.pose().inverse()
    index, dt = hold_segments(imu.stamps_ns, start_ns, end_ns)
    times, poses = [0.0], [np.eye(4)]
    for k, step in zip(index, dt, strict=True):
        pim.integrateMeasurement(imu.linear_acceleration[k], imu.angular_velocity[k], float(step))
        times.append(times[-1] + float(step))
        poses.append(inv_start.compose(pim.predict(start, pim.biasHat()).pose()).matrix())
    if len(times) < 2:
        raise DeskewError(f"no IMU motion over [{start_ns}, {end_ns}] ns")
    return SweepMotion(np.asarray(times), np.stack(poses))
