"""Deskewing on synthetic sweeps: a known motion, points measured in the moving frame,
deskewed back to the start frame."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from rugslam.config import SlamConfig
from rugslam.factors.imu import preintegration_params
from rugslam.slam.deskew import (
    DeskewError,
    NoPointTimeWarning,
    SweepMotion,
    column_times,
    deskew_points,
    deskew_sweep,
    imu_motion,
)
from rugslam.types import ImuSamples, Sweep, s_to_ns

PERIOD_S = 0.1
SPEED, YAW_RATE = 5.0, 2.0  # m/s forward, rad/s: a fast turn


def _arc_pose(t: np.ndarray | float) -> np.ndarray:
    """T_start_t of a robot driving a circle: forward SPEED, turning at YAW_RATE (exact)."""
    t = np.atleast_1d(t)
    poses = np.tile(np.eye(4), (len(t), 1, 1))
    poses[:, :3, :3] = [gtsam.Rot3.Yaw(YAW_RATE * s).matrix() for s in t]
    r = SPEED / YAW_RATE
    poses[:, 0, 3] = r * np.sin(YAW_RATE * t)
    poses[:, 1, 3] = r * (1 - np.cos(YAW_RATE * t))
    return poses


def _scene_and_sweep(n: int = 5000, seed: int = 0):
    """Static points in the start frame, and the sweep a clockwise-spinning lidar on the arc
    measures: point k at time t_k, in the lidar frame of t_k."""
    rng = np.random.default_rng(seed)
    times = np.sort(rng.uniform(0, PERIOD_S, n))
    azimuth = -2 * math.pi * times / PERIOD_S  # clockwise from azimuth 0
    rng_m = rng.uniform(5, 40, n)
    elev = rng.uniform(-0.3, 0.3, n)
    local = np.column_stack(
        [rng_m * np.cos(elev) * np.cos(azimuth), rng_m * np.cos(elev) * np.sin(azimuth), rng_m * np.sin(elev)]
    )
    # the lidar at t sees local[k]; the same point in the start frame:
    poses = _arc_pose(times)
    world = np.einsum("nij,nj->ni", poses[:, :3, :3], local) + poses[:, :3, 3]
    return world, Sweep(stamp_ns=10**18, xyz=local, time=times.astype(np.float32)), times


def test_sampled_motion_deskews_to_within_a_millimetre():
    world, sweep, times = _scene_and_sweep()
    samples = np.linspace(0, PERIOD_S, 41)  # IMU rate, 400 Hz
    motion = SweepMotion(samples, _arc_pose(samples))
    raw_error = np.linalg.norm(sweep.xyz - world, axis=1).max()
    error = np.linalg.norm(deskew_sweep(sweep, motion, PERIOD_S) - world, axis=1).max()
    assert raw_error > 0.4  # half a metre of skew at this speed: the test is not vacuous
    assert error < 1e-3, error


def test_imu_propagated_motion_deskews_to_within_a_millimetre():
    """IMU readings of the arc: gyro [0, 0, w]; specific force [0, v w, g] (centripetal + gravity)."""
    world, sweep, _ = _scene_and_sweep()
    slam = SlamConfig()
    hz = 400
    stamps = sweep.stamp_ns + s_to_ns(np.arange(-2, int(PERIOD_S * hz) + 3) / hz)
    n = len(stamps)
    imu = ImuSamples(
        stamps, np.tile([0, 0, YAW_RATE], (n, 1)), np.tile([0, SPEED * YAW_RATE, slam.gravity_m_s2], (n, 1))
    )
    motion = imu_motion(
        imu,
        sweep.stamp_ns,
        sweep.stamp_ns + s_to_ns(PERIOD_S),
        preintegration_params(slam),
        np.eye(3),
        np.array([SPEED, 0.0, 0.0]),
    )
    error = np.linalg.norm(deskew_sweep(sweep, motion, PERIOD_S) - world, axis=1).max()
    assert error < 1e-3, error


def test_constant_velocity_model_reproduces_a_constant_twist():
    """A screw motion (constant twist) is what the model assumes: it is undone to < 1 mm."""
    xi = np.array([0.05, -0.02, 0.2, 1.0, 0.2, 0.05])  # over one period: rad, m
    rng = np.random.default_rng(1)
    times = rng.uniform(0, PERIOD_S, 2000)
    world = rng.uniform(-30, 30, (2000, 3))
    poses = np.stack([gtsam.Pose3.Expmap(xi * t / PERIOD_S).matrix() for t in times])
    local = np.einsum("nji,nj->ni", poses[:, :3, :3], world - poses[:, :3, 3])  # R^T (p - t)
    motion = SweepMotion.constant_velocity(gtsam.Pose3.Expmap(xi).matrix(), PERIOD_S, steps=50)
    assert np.linalg.norm(deskew_points(local, times, motion) - world, axis=1).max() < 1e-3


def test_column_angle_fallback_recovers_times_and_warns():
    world, sweep, times = _scene_and_sweep(seed=2)
    np.testing.assert_allclose(column_times(sweep.xyz, PERIOD_S), times, atol=1e-4)
    samples = np.linspace(0, PERIOD_S, 41)
    no_time = Sweep(sweep.stamp_ns, sweep.xyz, time=None)
    with pytest.warns(NoPointTimeWarning, match="column angle"):
        out = deskew_sweep(no_time, SweepMotion(samples, _arc_pose(samples)), PERIOD_S)
    assert np.linalg.norm(out - world, axis=1).max() < 1e-2


def test_bad_motion_is_refused():
    with pytest.raises(DeskewError, match="increase"):
        SweepMotion(np.array([0.0, 0.0]), np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(DeskewError, match="point times"):
        deskew_points(np.zeros((3, 3)), np.zeros(2), SweepMotion.constant_velocity(np.eye(4), 0.1))
