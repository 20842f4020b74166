"""The IMU: specific force and angular rate in the IMU frame, from the true motion.

Specific force is f = R_map_imu^T (a - g) with g = (0, 0, -gravity) in map, a the IMU
origin's acceleration (lever arm included); angular rate is the body rate rotated into the
IMU frame. Noise follows the usual continuous-time model: white noise of density sigma
(per sqrt(Hz)) becomes sigma / sqrt(dt) per sample, and each bias is a random walk of density
sigma_b, stepping sigma_b * sqrt(dt) per sample, from a turn-on bias.
"""

from __future__ import annotations

import numpy as np

from rugslam.sim.robot import RobotTrajectory
from rugslam.sim.scenario import ImuSpec
from rugslam.types import ImuSamples


def true_imu(
    robot: RobotTrajectory, T_base_imu: np.ndarray, t_s: np.ndarray, gravity_mps2: float
) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free angular rate (N, 3) rad/s and specific force (N, 3) m/s^2 at times t_s."""
    motion = robot.state(t_s).offset(T_base_imu)
    lifted = motion.acceleration + np.array([0.0, 0.0, gravity_mps2])  # a - g
    specific_force = np.einsum("nji,nj->ni", motion.rotation, lifted)  # R^T (a - g)
    return motion.angular_velocity, specific_force


def simulate_imu(
    robot: RobotTrajectory,
    T_base_imu: np.ndarray,
    spec: ImuSpec,
    t_s: np.ndarray,
    stamps_ns: np.ndarray,
    rng: np.random.Generator,
) -> ImuSamples:
    """IMU samples at times t_s (s), stamped ``stamps_ns``, with noise unless ``noise_free``."""
    gyro, accel = true_imu(robot, T_base_imu, t_s, spec.gravity_mps2)
    if not spec.noise_free:
        n, dt = len(t_s), 1.0 / spec.rate_hz
        gyro = gyro + _bias(rng, n, spec.gyro_bias_init, spec.gyro_bias_walk, dt)
        gyro += rng.standard_normal((n, 3)) * spec.gyro_noise_density / np.sqrt(dt)
        accel = accel + _bias(rng, n, spec.accel_bias_init, spec.accel_bias_walk, dt)
        accel += rng.standard_normal((n, 3)) * spec.accel_noise_density / np.sqrt(dt)
    return ImuSamples(np.asarray(stamps_ns, dtype=np.int64), gyro, accel, "imu")


def _bias(rng: np.random.Generator, n: int, initial_std: float, walk_density: float, dt: float) -> np.ndarray:
    """A bias random walk (n, 3) from a Gaussian turn-on value."""
    start = rng.standard_normal(3) * initial_std
    steps = rng.standard_normal((n, 3)) * walk_density * np.sqrt(dt)
    steps[0] = 0.0
    return start + np.cumsum(steps, axis=0)
