"""Lidar odometry and loop-closure factors: BetweenFactorPose3 with Gaussian noise whose
information comes from the registration (rugslam.slam.registration, Pose3 tangent order:
rotation in rad first, then translation in m).

A registration gives ``T_map_j`` with uncertainty on the right (``T_map_j * Exp(xi)``); the
relative pose ``T_i_j = T_map_i^-1 T_map_j`` is perturbed on the right by the same ``xi``, so
the same information applies to the between factor unchanged.
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from rugslam.errors import RugslamError


class FactorError(RugslamError):
    """A factor cannot be built from these numbers."""


def _checked_information(information: np.ndarray) -> np.ndarray:
    info = np.asarray(information, dtype=np.float64)
    if info.shape != (6, 6) or not np.all(np.isfinite(info)):
        raise FactorError(f"lidar factor information must be a finite 6x6 matrix, got shape {info.shape}")
    info = 0.5 * (info + info.T)
    if np.linalg.eigvalsh(info).min() <= 0.0:
        raise FactorError("lidar factor information is not positive definite (a degenerate registration)")
    return info


def gaussian_noise(information: np.ndarray, huber_k: float | None = None) -> gtsam.noiseModel.Base:
    """Gaussian noise model from a 6x6 information; optionally inside a Huber kernel (loop
    closures: a wrong one then pulls with bounded force; ``huber_k`` in whitened units)."""
    noise = gtsam.noiseModel.Gaussian.Information(_checked_information(information))
    if huber_k is None:
        return noise
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(huber_k), noise)


def between_factor(
    i: int, j: int, T_i_j: np.ndarray, information: np.ndarray, huber_k: float | None = None
) -> gtsam.BetweenFactorPose3:
    """Factor on X(i), X(j) measuring the pose of keyframe j in keyframe i's frame."""
    return gtsam.BetweenFactorPose3(
        X(i), X(j), gtsam.Pose3(np.asarray(T_i_j)), gaussian_noise(information, huber_k)
    )


def pose_prior(i: int, T_map_i: np.ndarray, sigma_rot_rad: np.ndarray, sigma_trans_m: np.ndarray):
    """Prior on X(i) with per-axis standard deviations (roll, pitch, yaw rad; x, y, z m)."""
    sigmas = np.concatenate([np.broadcast_to(sigma_rot_rad, 3), np.broadcast_to(sigma_trans_m, 3)])
    return gtsam.PriorFactorPose3(
        X(i), gtsam.Pose3(np.asarray(T_map_i)), gtsam.noiseModel.Diagonal.Sigmas(sigmas)
    )
