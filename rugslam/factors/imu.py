"""IMU preintegration (Forster et al., "On-Manifold Preintegration", T-RO 2017) with GTSAM's
CombinedImuFactor: between keyframes i and j it ties X(i), V(i), B(i) to X(j), V(j), B(j), the
bias evolving as a random walk inside the factor.

Noise comes from the config as continuous-time densities (the form datasheets and Allan
variance give): GTSAM's covariances are their squares, in (unit)^2/Hz, and GTSAM discretises
them with each sample's dt. Gravity points along -z of the map frame (REP-103), so an IMU at
rest, z up, reads +g on z; ``MakeSharedU`` says exactly that.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from rugslam.errors import RugslamError
from rugslam.types import NS_PER_S, ImuSamples

if TYPE_CHECKING:
    from rugslam.config import SlamConfig


class ImuError(RugslamError):
    """IMU samples that cannot be integrated (out of order, missing, not finite)."""


def preintegration_params(
    slam: SlamConfig, T_body_imu: np.ndarray | None = None
) -> gtsam.PreintegrationCombinedParams:
    """CombinedImuFactor parameters from the config's noise densities; gravity along -z.

    ``T_body_imu`` is the IMU's pose in the frame the states X(i) live in, when they are not
    the IMU's own frame (e.g. states in the lidar frame: T_lidar_imu).
    """
    params = gtsam.PreintegrationCombinedParams.MakeSharedU(slam.gravity_m_s2)
    I3 = np.eye(3)
    params.setAccelerometerCovariance(I3 * slam.imu_acc_noise_density**2)  # (m/s^2)^2/Hz
    params.setGyroscopeCovariance(I3 * slam.imu_gyro_noise_density**2)  # (rad/s)^2/Hz
    params.setIntegrationCovariance(I3 * slam.imu_integration_sigma**2)
    params.setBiasAccCovariance(I3 * slam.imu_acc_bias_random_walk**2)  # (m/s^3)^2/Hz
    params.setBiasOmegaCovariance(I3 * slam.imu_gyro_bias_random_walk**2)  # (rad/s^2)^2/Hz
    if T_body_imu is not None:
        params.setBodyPSensor(gtsam.Pose3(np.asarray(T_body_imu, dtype=np.float64)))
    return params


def bias_prior(i: int, slam: SlamConfig, bias: gtsam.imuBias.ConstantBias | None = None):
    """Prior on B(i) (accelerometer m/s^2, gyroscope rad/s) with the config's initial stds."""
    sigmas = np.array([slam.imu_acc_bias_prior_sigma] * 3 + [slam.imu_gyro_bias_prior_sigma] * 3)
    return gtsam.PriorFactorConstantBias(
        B(i), bias or gtsam.imuBias.ConstantBias(), gtsam.noiseModel.Diagonal.Sigmas(sigmas)
    )


def check_samples(imu: ImuSamples) -> None:
    """Raise ImuError unless stamps increase strictly and every value is finite."""
    if len(imu) == 0:
        raise ImuError("no IMU samples to integrate")
    if np.any(np.diff(imu.stamps_ns) <= 0):
        k = int(np.flatnonzero(np.diff(imu.stamps_ns) <= 0)[0])
        raise ImuError(f"IMU stamps out of order or repeated at sample {k + 1} ({imu.stamps_ns[k + 1]} ns)")
    if not (np.all(np.isfinite(imu.angular_velocity)) and np.all(np.isfinite(imu.linear_acceleration))):
        raise ImuError("IMU samples contain NaN or infinite values")


def hold_segments(stamps_ns: np.ndarray, start_ns: int, end_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold over [start, end]: (sample index, dt in s) of each constant piece.

    Sample k holds from its own stamp to the next one's; before the first sample the first one
    holds (a sweep may start a moment before the IMU message that covers it).
    """
    if end_ns < start_ns:
        raise ImuError(f"integration interval ends before it starts ({start_ns} > {end_ns} ns)")
    inner = stamps_ns[(stamps_ns > start_ns) & (stamps_ns < end_ns)]
    edges = np.concatenate([[start_ns], inner, [end_ns]]).astype(np.int64)
    index = np.clip(np.searchsorted(stamps_ns, edges[:-1], side="right") - 1, 0, len(stamps_ns) - 1)
    dt = np.diff(edges) / NS_PER_S
    keep = dt > 0
    return index[keep], dt[keep]


def integrate(
    pim: gtsam.PreintegratedCombinedMeasurements, imu: ImuSamples, start_ns: int, end_ns: int
) -> None:
    """Add the IMU's motion over [start, end] (ns) to ``pim``."""
    check_samples(imu)
    index, dt = hold_segments(imu.stamps_ns, start_ns, end_ns)
    acc, gyro = imu.linear_acceleration, imu.angular_velocity
    for k, step in zip(index, dt, strict=True):
        pim.integrateMeasurement(acc[k], gyro[k], float(step))


def imu_factor(i: int, j: int, pim: gtsam.PreintegratedCombinedMeasurements) -> gtsam.CombinedImuFactor:
    """CombinedImuFactor between keyframes i and j."""
    return gtsam.CombinedImuFactor(X(i), V(i), X(j), V(j), B(i), B(j), pim)


def predict(
    pim: gtsam.PreintegratedCombinedMeasurements,
    T_map_i: np.ndarray,
    v_map_i: np.ndarray,
    bias: gtsam.imuBias.ConstantBias | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(T_map_j, v_map_j) propagated from state i through ``pim`` (IMU-rate propagation)."""
    state = gtsam.NavState(gtsam.Pose3(np.asarray(T_map_i)), np.asarray(v_map_i, dtype=np.float64))
    out = pim.predict(state, bias or pim.biasHat())
    return out.pose().matrix(), np.asarray(out.velocity())


def gravity_aligned_rotation(specific_force: np.ndarray) -> np.ndarray:
    """R_map_imu (3x3) with the yaw set to 0, from accelerometer samples at (near) rest.

    At rest the IMU reads f = R^T [0, 0, g]; for R = Rz(yaw) Ry(pitch) Rx(roll) that is
    g [-sin p, cos p sin r, cos p cos r], so roll = atan2(fy, fz), pitch = atan2(-fx, |(fy, fz)|).
    """
    f = np.mean(np.atleast_2d(specific_force), axis=0)
    if not np.all(np.isfinite(f)) or np.linalg.norm(f) < 1e-3:
        raise ImuError("cannot find gravity: the accelerometer's mean reading is ~0 or not finite")
    roll = math.atan2(f[1], f[2])
    pitch = math.atan2(-f[0], math.hypot(f[1], f[2]))
    return gtsam.Rot3.Ypr(0.0, pitch, roll).matrix()
