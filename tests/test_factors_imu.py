"""IMU preintegration set-up: units and gravity on synthetic motion, then the real KITTI IMU
stream in the gtsam wheel fused with its GPS fixes."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, V, X

from rugslam.config import SlamConfig
from rugslam.factors.imu import (
    ImuError,
    bias_prior,
    gravity_aligned_rotation,
    hold_segments,
    imu_factor,
    integrate,
    predict,
    preintegration_params,
)
from rugslam.factors.isam import Isam
from rugslam.types import ImuSamples, s_to_ns


def _constant_imu(acc, gyro, seconds: float = 1.0, hz: float = 200.0) -> ImuSamples:
    n = int(seconds * hz) + 1
    stamps = s_to_ns(np.arange(n) / hz)
    return ImuSamples(stamps, np.tile(gyro, (n, 1)), np.tile(acc, (n, 1)))


def test_at_rest_the_imu_reads_plus_g_and_stays_put():
    """Gravity is along -z: +g on the accelerometer's z means no motion at all."""
    slam = SlamConfig()
    pim = gtsam.PreintegratedCombinedMeasurements(preintegration_params(slam))
    integrate(pim, _constant_imu([0, 0, slam.gravity_m_s2], [0, 0, 0], 2.0), 0, s_to_ns(2.0))
    T, v = predict(pim, np.eye(4), np.zeros(3))
    assert np.abs(T[:3, 3]).max() < 1e-9 and np.abs(v).max() < 1e-9
    assert pim.deltaTij() == pytest.approx(2.0)


def test_constant_acceleration_and_turn_rate_integrate_exactly():
    """1 m/s^2 forward for 2 s: 2 m, 2 m/s; 0.5 rad/s yaw for 2 s: 1 rad."""
    slam = SlamConfig()
    pim = gtsam.PreintegratedCombinedMeasurements(preintegration_params(slam))
    integrate(pim, _constant_imu([1.0, 0, slam.gravity_m_s2], [0, 0, 0], 2.0), 0, s_to_ns(2.0))
    T, v = predict(pim, np.eye(4), np.zeros(3))
    np.testing.assert_allclose(T[:3, 3], [2.0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(v, [2.0, 0, 0], atol=1e-9)
    pim = gtsam.PreintegratedCombinedMeasurements(preintegration_params(slam))
    integrate(pim, _constant_imu([0, 0, slam.gravity_m_s2], [0, 0, 0.5], 2.0), 0, s_to_ns(2.0))
    T, _ = predict(pim, np.eye(4), np.zeros(3))
    assert gtsam.Rot3(T[:3, :3]).yaw() == pytest.approx(1.0, abs=1e-9)


def test_noise_densities_are_squared_into_covariances():
    slam = SlamConfig(imu_acc_noise_density=0.02, imu_gyro_noise_density=0.003, imu_acc_bias_random_walk=1e-4)
    params = preintegration_params(slam)
    np.testing.assert_allclose(params.getAccelerometerCovariance(), np.eye(3) * 4e-4)
    np.testing.assert_allclose(params.getGyroscopeCovariance(), np.eye(3) * 9e-6)
    np.testing.assert_allclose(params.getBiasAccCovariance(), np.eye(3) * 1e-8)
    np.testing.assert_allclose(params.n_gravity, [0, 0, -slam.gravity_m_s2])


def test_hold_segments_cover_the_interval_exactly():
    stamps = np.array([10, 20, 30, 40], dtype=np.int64)
    index, dt = hold_segments(stamps, 5, 35)
    assert index.tolist() == [0, 0, 1, 2]  # before the first sample, the first one holds
    np.testing.assert_allclose(dt * 1e9, [5, 10, 10, 5])  # edges 5 10 20 30 35
    assert sum(dt) == pytest.approx(30e-9)


def test_gravity_alignment_recovers_roll_and_pitch():
    R_true = gtsam.Rot3.Ypr(0.0, 0.2, -0.3).matrix()
    f = R_true.T @ np.array([0, 0, 9.81])  # what a tilted IMU at rest reads
    np.testing.assert_allclose(gravity_aligned_rotation(f[None, :]), R_true, atol=1e-12)


def test_out_of_order_imu_is_a_clear_error():
    imu = _constant_imu([0, 0, 9.8], [0, 0, 0], 0.1)
    imu.stamps_ns[3] = imu.stamps_ns[1]
    pim = gtsam.PreintegratedCombinedMeasurements(preintegration_params(SlamConfig()))
    with pytest.raises(ImuError, match="out of order"):
        integrate(pim, imu, 0, int(imu.stamps_ns[-1]))


def _kitti():
    meta = np.loadtxt(gtsam.findExampleDataFile("KittiEquivBiasedImu_metadata.txt"), skiprows=1)
    imu = np.loadtxt(gtsam.findExampleDataFile("KittiEquivBiasedImu.txt"), skiprows=1)[
        1:
    ]  # row 0: dt is a stamp
    gps = np.loadtxt(gtsam.findExampleDataFile("KittiGps_converted.txt"), skiprows=1, delimiter=",")
    samples = ImuSamples(s_to_ns(imu[:, 0]), imu[:, 5:8], imu[:, 2:5])
    slam = SlamConfig(
        imu_acc_noise_density=meta[6],
        imu_gyro_noise_density=meta[7],
        imu_integration_sigma=1e-8,  # the metadata says 0
        imu_acc_bias_random_walk=meta[9],
        imu_gyro_bias_random_walk=meta[10],
    )
    return slam, samples, gps[1:201]  # fix 0 precedes a 2 s gap in the IMU stream


def test_kitti_imu_with_sparse_gps_tracks_the_held_out_fixes():
    """States at every GPS fix (1 Hz, 200 s, 1.4 km of driving); GPS factors on every 10th.

    The 180 fixes in between are held out: only the CombinedImuFactor chain, with the data
    set's published noise densities, carries the car across the 9 s gaps. Measured: held-out
    RMS 2.45 m, max 6.2 m, while linear interpolation between the fixes used gives 8.8 m RMS.
    Bounds: RMS < 3 m and under half of interpolation's, max < 8 m (a wrong gravity sign or
    noise unit misses these by tens of metres). The fixes used are fitted to 2.3 m RMS, not
    to their 0.5 m sigma: the published densities make the IMU stiffer than the data.
    """
    slam, samples, gps = _kitti()
    every, gps_sigma = 10, 0.5
    stamps = s_to_ns(gps[:, 0])
    params = preintegration_params(slam)
    # initial state: roll/pitch from gravity, heading and velocity from the first two fixes
    step = gps[1, 1:4] - gps[0, 1:4]
    T0 = np.eye(4)
    T0[:3, :3] = gtsam.Rot3.Yaw(math.atan2(step[1], step[0])).matrix() @ gravity_aligned_rotation(
        samples.linear_acceleration[:20]
    )
    T0[:3, 3] = gps[0, 1:4]
    v0 = step / (gps[1, 0] - gps[0, 0])
    isam = Isam()
    isam.add(
        gtsam.PriorFactorPose3(
            X(0), gtsam.Pose3(T0), gtsam.noiseModel.Diagonal.Sigmas([0.05] * 2 + [0.3] + [1.0] * 3)
        )
    )
    isam.add(gtsam.PriorFactorVector(V(0), v0, gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    isam.add(bias_prior(0, slam))
    isam.insert(X(0), gtsam.Pose3(T0))
    isam.insert(V(0), v0)
    isam.insert(B(0), gtsam.imuBias.ConstantBias())
    isam.update()
    gps_noise = gtsam.noiseModel.Isotropic.Sigma(3, gps_sigma)
    for i in range(1, len(gps)):
        pim = gtsam.PreintegratedCombinedMeasurements(params, isam.bias(i - 1))
        integrate(pim, samples, int(stamps[i - 1]), int(stamps[i]))
        isam.add(imu_factor(i - 1, i, pim))
        T_pred, v_pred = predict(pim, isam.pose(i - 1), isam.velocity(i - 1), isam.bias(i - 1))
        isam.insert(X(i), gtsam.Pose3(T_pred))
        isam.insert(V(i), v_pred)
        isam.insert(B(i), isam.bias(i - 1))
        if i % every == 0:
            isam.add(gtsam.GPSFactor(X(i), gps[i, 1:4], gps_noise))
        isam.update()

    positions = np.array([isam.pose(i)[:3, 3] for i in range(len(gps))])
    errors = np.linalg.norm(positions - gps[:, 1:4], axis=1)
    used = np.arange(0, len(gps), every)
    held = np.setdiff1d(np.arange(1, used[-1]), used)
    interp = np.column_stack([np.interp(gps[:, 0], gps[used, 0], gps[used, k]) for k in (1, 2, 3)])
    interp_rms = np.sqrt(np.mean(np.sum((interp[held] - gps[held, 1:4]) ** 2, axis=1)))
    held_rms = np.sqrt(np.mean(errors[held] ** 2))
    assert held_rms < 3.0 and held_rms < 0.5 * interp_rms, (held_rms, interp_rms)
    assert errors[held].max() < 8.0
    assert np.sqrt(np.mean(errors[used[1:]] ** 2)) < 3.0
    acc_bias = isam.bias(len(gps) - 1).accelerometer()
    assert np.linalg.norm(acc_bias) < 0.2  # m/s^2: a plausible MEMS/FOG-grade bias, not a sink
