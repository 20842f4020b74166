"""Scan registration over small_gicp: GICP against a k-d tree, or VGICP against a voxel map.

The result carries the pose ``T_target_source`` and a 6x6 information matrix in GTSAM's
``Pose3`` tangent order, rotation first, then translation: ``xi = [omega (rad), v (m)]``,
perturbing the pose on the right, ``T * Exp(xi)``. small_gicp linearises its cost in exactly
that order and on that side (checked numerically in tests/test_registration.py), so its
Gauss-Newton Hessian ``H`` maps onto a ``gtsam.noiseModel.Gaussian.Information`` unchanged.

small_gicp's point covariances are regularised to a fixed shape (eigenvalues 1, 1, 1e-3), so
``H`` is only known up to scale. The scale is the residual variance per degree of freedom,
``s^2 = 2 * error / (inliers - 6)``, as for any least-squares estimate; since neighbouring
residuals are correlated the result is still optimistic, so a floor (``min_sigma``) is added
to the covariance. Where ``H`` is weak in some direction (a flat floor leaves x, y and yaw about
1000 times less constrained than z, roll and pitch) the information says so, until the floor
caps it; a singular ``H`` still gives a finite information.

The correspondence threshold adapts as KISS-ICP's paper describes (Vizzo et al., RA-L 2023,
sec. III-C): the deviation of each registration from its prediction is measured as
``delta = 2 r_max sin(theta / 2) + |dt|`` (the largest displacement that correction causes to a
point at the sensor's range), and the threshold is three times the RMS of the deviations seen
so far that exceed a minimum motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import small_gicp

from rugslam.config import SlamConfig, default
from rugslam.errors import RugslamError

METHODS = ("gicp", "vgicp")


class RegistrationError(RugslamError):
    """Registration cannot run on this input (too few points, bad parameters)."""


@dataclass(frozen=True)
class RegistrationSettings:
    """How to preprocess and register; units in the names."""

    # defaults: the config's (SlamConfig), for tests and tools that build settings by hand
    method: str = default(SlamConfig, "registration_method")
    voxel_m: float = default(SlamConfig, "registration_voxel_m")  # source (and target) downsampling
    neighbors: int = default(SlamConfig, "registration_neighbors")  # points per covariance estimate
    max_iterations: int = default(SlamConfig, "registration_max_iterations")
    vgicp_voxel_m: float = 1.0  # m, VGICP's Gaussian voxel size (from_config: the local map's)
    min_sigma_m: float = default(SlamConfig, "lidar_min_sigma_m")  # covariance floor, translation
    min_sigma_rad: float = default(SlamConfig, "lidar_min_sigma_rad")  # covariance floor, rotation
    num_threads: int = default(SlamConfig, "registration_threads")

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise RegistrationError(f"unknown registration method {self.method!r} (expected gicp or vgicp)")

    @staticmethod
    def from_config(slam: SlamConfig) -> RegistrationSettings:
        """Settings from the config's ``slam`` section."""
        return RegistrationSettings(
            method=slam.registration_method,
            voxel_m=slam.registration_voxel_m,
            neighbors=slam.registration_neighbors,
            max_iterations=slam.registration_max_iterations,
            vgicp_voxel_m=slam.map_voxel_m,
            min_sigma_m=slam.lidar_min_sigma_m,
            min_sigma_rad=slam.lidar_min_sigma_rad,
            num_threads=slam.registration_threads,
        )


@dataclass(frozen=True)
class Registration:
    """One registration's outcome."""

    T_target_source: np.ndarray  # (4, 4)
    information: np.ndarray  # (6, 6), Pose3 tangent order [rot (rad), trans (m)], right perturbation
    converged: bool
    iterations: int
    num_inliers: int
    num_source: int  # source points after downsampling
    rmse: float  # unitless, whitened residual RMS (sqrt of 2 error / inliers)

    @property
    def inlier_fraction(self) -> float:
        """Share of source points with a correspondence (0..1): a loop closure's fitness."""
        return self.num_inliers / self.num_source if self.num_source else 0.0

    @property
    def covariance(self) -> np.ndarray:
        """(6, 6) covariance, same order and units as ``information``."""
        return np.linalg.inv(self.information)


class Target:
    """A preprocessed registration target: downsampled points with covariances, plus the
    k-d tree (GICP) or Gaussian voxel map (VGICP) that answers correspondence queries."""

    def __init__(self, points: np.ndarray, settings: RegistrationSettings, downsample: bool = True):
        self.settings = settings
        self.cloud, self.tree = _preprocess(points, settings, downsample)
        self._xyz: np.ndarray | None = None
        self.voxels: small_gicp.GaussianVoxelMap | None = None
        if settings.method == "vgicp":
            self.voxels = small_gicp.GaussianVoxelMap(settings.vgicp_voxel_m)
            self.voxels.insert(self.cloud)

    def __len__(self) -> int:
        return int(self.cloud.size())

    @property
    def xyz(self) -> np.ndarray:
        """(N, 3) the prepared points (m), read once from small_gicp."""
        if self._xyz is None:
            self._xyz = np.asarray(self.cloud.points())[:, :3].copy()
        return self._xyz


def _preprocess(
    points: np.ndarray, settings: RegistrationSettings, downsample: bool
) -> tuple[small_gicp.PointCloud, small_gicp.KdTree]:
    points = np.ascontiguousarray(np.asarray(points, dtype=np.float64)[:, :3])
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < settings.neighbors:
        raise RegistrationError(f"too few points to register: {len(points)} (need {settings.neighbors})")
    if downsample:
        return small_gicp.preprocess_points(
            points, settings.voxel_m, num_neighbors=settings.neighbors, num_threads=settings.num_threads
        )
    cloud = small_gicp.PointCloud(points)
    tree = small_gicp.KdTree(cloud, num_threads=settings.num_threads)
    small_gicp.estimate_covariances(cloud, tree, settings.neighbors, settings.num_threads)
    return cloud, tree


def information_from_hessian(
    H: np.ndarray, error: float, num_inliers: int, min_sigma_rad: float, min_sigma_m: float
) -> np.ndarray:
    """Information (6, 6) of a registration, from its Gauss-Newton Hessian (see module doc).

    covariance = s^2 H^-1 + F with F = diag(min_sigma_rad^2 x3, min_sigma_m^2 x3), computed
    without inverting H (Woodbury): info = F^-1 - F^-1 (H / s^2 + F^-1)^-1 F^-1, so a singular
    H (a degenerate scene) gives a finite, rank-deficient-but-floored information.
    """
    dof = max(num_inliers - 6, 1)
    s2 = max(2.0 * error / dof, 1e-12)
    F_inv = np.diag([min_sigma_rad**-2] * 3 + [min_sigma_m**-2] * 3)
    inner = np.linalg.inv(np.asarray(H, dtype=np.float64) / s2 + F_inv)
    info = F_inv - F_inv @ inner @ F_inv
    return 0.5 * (info + info.T)


def register(
    source: np.ndarray | Target,
    target: Target,
    T_init: np.ndarray | None = None,
    max_correspondence_m: float = 1.0,
) -> Registration:
    """Align ``source`` (raw (N, 3) points in its own frame, or a prepared Target) to ``target``.

    Returns ``T_target_source``, the source frame's pose in the target's frame.
    """
    settings = target.settings
    src = source if isinstance(source, Target) else Target(source, _source_settings(settings))
    T0 = np.eye(4) if T_init is None else np.asarray(T_init, dtype=np.float64)
    common = dict(
        init_T_target_source=T0,
        max_correspondence_distance=float(max_correspondence_m),
        num_threads=settings.num_threads,
        max_iterations=settings.max_iterations,
    )
    if target.voxels is not None:
        result = small_gicp.align(target.voxels, src.cloud, **common)
    else:
        result = small_gicp.align(target.cloud, src.cloud, target.tree, registration_type="GICP", **common)
    inliers = int(result.num_inliers)
    return Registration(
        T_target_source=np.asarray(result.T_target_source, dtype=np.float64),
        information=information_from_hessian(
            result.H, result.error, inliers, settings.min_sigma_rad, settings.min_sigma_m
        ),
        converged=bool(result.converged),
        iterations=int(result.iterations),
        num_inliers=inliers,
        num_source=len(src),
        rmse=math.sqrt(2.0 * result.error / inliers) if inliers else math.inf,
    )


def _source_settings(settings: RegistrationSettings) -> RegistrationSettings:
    # the source never needs a voxel map of its own
    return RegistrationSettings(**{**settings.__dict__, "method": "gicp"})


# ---------------------------------------------------------------------------------------
# adaptive correspondence threshold (KISS-ICP paper, sec. III-C)


def model_deviation(T_correction: np.ndarray, max_range_m: float) -> float:
    """m, the largest point displacement a correction causes within the sensor's range.

    ``2 r_max sin(theta / 2)`` for its rotation angle theta, plus its translation's length.
    """
    cos_theta = np.clip((np.trace(T_correction[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    theta = math.acos(cos_theta)
    return 2.0 * max_range_m * math.sin(theta / 2.0) + float(np.linalg.norm(T_correction[:3, 3]))


class AdaptiveThreshold:
    """Correspondence threshold from the history of prediction errors (KISS-ICP, sec. III-C).

    ``tau = 3 sigma``, ``sigma^2`` the mean squared model deviation over the registrations whose
    deviation exceeded ``min_motion_m``; ``initial_m`` until there is one. A floor keeps the
    threshold at least one voxel: downsampled points are that far apart, so a smaller
    threshold would reject correct correspondences. A ceiling keeps it bounded: the rule scales
    rotation errors by the sensor's maximum range, so a few fast turns would grow it to tens of
    metres, every point would match, and registration could settle anywhere.
    """

    def __init__(
        self,
        initial_m: float,
        min_motion_m: float,
        max_range_m: float,
        floor_m: float = 0.0,
        ceiling_m: float = math.inf,
    ):
        self.initial_m = initial_m
        self.min_motion_m = min_motion_m
        self.max_range_m = max_range_m
        self.floor_m = floor_m
        self.ceiling_m = ceiling_m
        self._sum_sq = 0.0
        self._count = 0

    def update(self, T_predicted: np.ndarray, T_estimated: np.ndarray) -> None:
        """Record one registration: its prediction and its result (both 4x4, same frame)."""
        deviation = model_deviation(np.linalg.inv(T_predicted) @ T_estimated, self.max_range_m)
        if deviation > self.min_motion_m:
            self._sum_sq += deviation**2
            self._count += 1

    @property
    def value_m(self) -> float:
        """m, the threshold for the next registration."""
        if self._count == 0:
            return min(self.initial_m, self.ceiling_m)
        return min(max(3.0 * math.sqrt(self._sum_sq / self._count), self.floor_m), self.ceiling_m)
