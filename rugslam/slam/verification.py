"""Registration that cannot silently succeed: evidence that can fail, and recovery.

A registration's own inlier count is no evidence: it counts correspondences within the
threshold it was run with, and an adaptive threshold that has grown to tens of metres makes
every point an inlier. Each registration is judged instead by:

- the **aligned fraction**: the share of the sweep's points within the local map's reach
  (``reach_m`` of the sensor: the map holds nothing farther, so a point out there says
  nothing either way) that lie within a fixed, tight ``check_distance_m`` of the map's local
  surface (point-to-plane, so a sparse lidar's points between the map's rings count) after
  registration. A wrong minimum leaves much of the sweep in the air: right ones score
  0.97-1.0 on the real lidar-only set, 0.88-0.95 on a simulated 16-beam lidar, and in the
  simulated forest 0.54-0.91 of all the points but 0.82-1.0 of those within reach (sim05;
  leaves are noisy), while the ground stays on its plane under a wrong yaw. So the bar is
  relative: ``aligned_drop`` times the median of the last passing sweeps, and at least
  ``min_aligned_fraction``;
- **agreement with the IMU**, when there is one: the registered rotation since the previous
  sweep may differ from the IMU's by at most ``max_imu_disagreement_rad`` (the gyro is right
  to a fraction of a degree over 0.1 s; lidar wrong minima are off by tens);
- **degeneracy** (reported, not failed): the translation block of the registration's
  information is ill-conditioned in a corridor or an open field; the factor's information
  already says which direction is unconstrained, so the graph copes.

When the first registration is judged bad, the sweep is registered again from other starting
guesses (the prediction, no motion since the previous sweep, and each of those turned about
the lidar's z axis by a few yaw steps, because fast turns are where predictions fail) and the
guess whose result is aligned best is kept. If none passes, the sweep has failed: the pose
stays the prediction and its points stay out of the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rugslam.geometry import rotation_angle, transform_points, within_range
from rugslam.slam.registration import Registration, RegistrationError, Target, register

if TYPE_CHECKING:
    from rugslam.config import SlamConfig


@dataclass(frozen=True)
class CheckSettings:
    """How registrations are judged and recovered; units in the names."""

    @staticmethod
    def from_config(slam: SlamConfig) -> CheckSettings:
        return CheckSettings(
            check_distance_m=slam.registration_check_distance_m,
            min_aligned_fraction=slam.registration_min_aligned_fraction,
            aligned_drop=slam.registration_aligned_drop,
            min_inlier_fraction=slam.registration_min_inlier_fraction,
            max_imu_disagreement_rad=slam.registration_max_imu_disagreement_rad,
            degenerate_ratio=slam.registration_degenerate_ratio,
            recovery_yaw_step_rad=slam.recovery_yaw_step_rad,
            recovery_max_yaw_rad=slam.recovery_max_yaw_rad,
            recovery=slam.recovery,
            reach_m=slam.map_radius_m,
        )

    check_distance_m: float
    min_aligned_fraction: float
    aligned_drop: float  # a sweep passes above this share of the recent median aligned fraction
    min_inlier_fraction: float  # of the registration's own correspondences, at its threshold
    max_imu_disagreement_rad: float
    degenerate_ratio: float
    recovery_yaw_step_rad: float
    recovery_max_yaw_rad: float
    recovery: bool = True
    # m, range within which the sweep's points are checked: the local map's radius. Without it,
    # a robot that comes out onto open ground and sees far (sim05: a third of the sweep beyond
    # 50 m within 2 s) fails right registrations, whose points within reach are 0.90 aligned
    reach_m: float = math.inf


@dataclass(frozen=True)
class Verified:
    """A registration and the evidence on it."""

    registration: Registration
    aligned_fraction: float  # 0..1, see the module doc
    imu_disagreement_rad: float  # nan without an IMU
    degenerate: bool
    imu_angle_rad: float = math.nan  # the IMU's rotation since the previous sweep
    lidar_angle_rad: float = math.nan  # the registration's

    def passes(self, settings: CheckSettings, bar: float) -> bool:
        """True when aligned above ``bar`` (0..1) and agreeing with the IMU."""
        if self.aligned_fraction < bar:
            return False
        if self.registration.inlier_fraction < settings.min_inlier_fraction:
            return False
        return not self.imu_disagreement_rad > settings.max_imu_disagreement_rad  # nan passes


@dataclass(frozen=True)
class Outcome:
    """What verification made of one sweep: the kept registration (None: failed)."""

    verified: Verified | None  # the best attempt, passing or not
    ok: bool
    recovered: bool  # the first attempt failed, another guess passed
    attempts: int

    @property
    def registration(self) -> Registration | None:
        return self.verified.registration if self.ok and self.verified is not None else None


#: points of a sweep the check looks at (evenly spread over the sweep), neighbours per local plane.
#: The neighbour search is most of the check's time; 1000 points give the fraction to about
#: 1.4 points in a hundred (binomial, at 0.75), against a bar some 20 points below the sweeps'
#: median, and leave the decisions on the test recordings as 2000 did (identical poses).
CHECK_POINTS = 1000
PLANE_NEIGHBORS = 6


def aligned_fraction(points: np.ndarray, T: np.ndarray, target: Target, distance_m: float) -> float:
    """Share (0..1) of ``points`` (source frame) that lie on the target's surface after ``T``.

    A point is on the surface when it is within ``distance_m`` of the plane through its nearest
    target points, and its nearest target point is within ``4 distance_m`` (a plane is only
    local). Point-to-plane, not point-to-point: a sparse lidar's new sweep falls between the
    map's scan rings, far from any map point but on the same ground.
    """
    if len(points) == 0:
        return 0.0
    pick = np.unique(np.linspace(0, len(points) - 1, min(len(points), CHECK_POINTS)).astype(np.int64))
    moved = np.ascontiguousarray(transform_points(T, points[pick]))
    k = min(PLANE_NEIGHBORS, len(target))
    index, sq = target.tree.batch_knn_search(moved, k, target.settings.num_threads)
    index, sq = np.asarray(index), np.asarray(sq)
    found = index[:, 0] >= 0
    neighbours = target.xyz[np.where(index >= 0, index, 0)]  # (M, k, 3)
    centre = neighbours.mean(axis=1)
    spread = neighbours - centre[:, None, :]
    normal = least_spread_directions(np.einsum("mki,mkj->mij", spread, spread))
    off_plane = np.abs(np.einsum("mi,mi->m", moved - centre, normal))
    near = found & (sq[:, 0] <= (4.0 * distance_m) ** 2)
    return float(np.mean(near & (off_plane <= distance_m)))


def least_spread_directions(S: np.ndarray) -> np.ndarray:
    """(M, 3) unit eigenvectors of the smallest eigenvalue of symmetric (M, 3, 3) matrices.

    Closed form, vectorised over the six distinct entries (numpy's batched ``eigh`` is about
    three times slower on the check's 2000 matrices): the smallest eigenvalue by the
    trigonometric solution of the characteristic cubic (Smith, CACM 1961), then the eigenvector
    as the longest cross product of two rows of ``S - lambda_min I`` (each row is orthogonal to
    it). Where every cross product vanishes (no spread, or the two smallest eigenvalues equal:
    no single normal) the x axis is returned, as ``eigh`` does for a zero matrix. Where the two
    smallest eigenvalues differ by less than about 1e-6 of the largest (a straight line of
    points) the result is some direction across the line, as good a normal as any.
    """
    S = np.asarray(S, dtype=np.float64)
    a, b, c = S[:, 0, 0], S[:, 1, 1], S[:, 2, 2]
    d, e, f = S[:, 0, 1], S[:, 0, 2], S[:, 1, 2]
    q = (a + b + c) / 3.0
    a0, b0, c0 = a - q, b - q, c - q  # B = S - q I
    p = np.sqrt((a0 * a0 + b0 * b0 + c0 * c0 + 2.0 * (d * d + e * e + f * f)) / 6.0)
    det = a0 * (b0 * c0 - f * f) - d * (d * c0 - f * e) + e * (d * f - b0 * e)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(p > 0, det / (2.0 * p**3), 0.0)
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    # rows of A = S - lam I: (a', d, e), (d, b', f), (e, f, c')
    a1, b1, c1 = a - lam, b - lam, c - lam
    x01 = np.stack([d * f - e * b1, e * d - a1 * f, a1 * b1 - d * d], axis=1)  # row0 x row1
    x02 = np.stack([d * c1 - e * f, e * e - a1 * c1, a1 * f - d * e], axis=1)  # row0 x row2
    x12 = np.stack([b1 * c1 - f * f, f * e - d * c1, d * f - b1 * e], axis=1)  # row1 x row2
    candidates = np.stack([x01, x02, x12], axis=1)  # (M, 3, 3)
    norms = np.einsum("mci,mci->mc", candidates, candidates)
    best = np.argmax(norms, axis=1)
    rows = np.arange(len(S))
    vector, length2 = candidates[rows, best], norms[rows, best]
    scale = np.maximum(np.abs(a1), np.maximum(np.abs(b1), np.abs(c1))) + np.abs(d) + np.abs(e) + np.abs(f)
    # a cross product of rows of size `scale` below 1e-14 scale^2 is rounding noise: no normal
    defined = length2 > 1e-28 * scale**4
    out = np.zeros((len(S), 3))
    out[:, 0] = 1.0
    out[defined] = vector[defined] / np.sqrt(length2[defined])[:, None]
    return out


def is_degenerate(information: np.ndarray, ratio: float) -> bool:
    """True when the translation block's smallest eigenvalue is below ``ratio`` times its largest."""
    eig = np.linalg.eigvalsh(0.5 * (information[3:, 3:] + information[3:, 3:].T))
    return bool(eig[0] < ratio * eig[-1])


def yaw_turn(angle_rad: float) -> np.ndarray:
    """4x4 rotation about z by ``angle_rad``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


class Verifier:
    """Registers a sweep to the local map, judges it, and recovers from other guesses."""

    #: passing sweeps whose median sets the bar
    HISTORY = 20

    def __init__(self, settings: CheckSettings):
        self.settings = settings
        self._history: list[float] = []
        self.failing = 0  # consecutive failed sweeps

    @property
    def bar(self) -> float:
        """The aligned fraction (0..1) a registration needs now."""
        s = self.settings
        if not self._history:
            return s.min_aligned_fraction
        return max(s.min_aligned_fraction, s.aligned_drop * float(np.median(self._history)))

    def _passes(self, v: Verified) -> bool:
        return v.passes(self.settings, self.bar)

    def _attempt(
        self,
        source: Target,
        points: np.ndarray,
        target: Target,
        T_init: np.ndarray,
        threshold_m: float,
        T_prev: np.ndarray,
        R_imu: np.ndarray | None,
    ) -> Verified | None:
        try:
            reg = register(source, target, T_init, threshold_m)
        except RegistrationError:
            return None
        s = self.settings
        aligned = aligned_fraction(points, reg.T_target_source, target, s.check_distance_m)
        disagreement = imu_angle = lidar_angle = math.nan
        if R_imu is not None:  # the sweep-to-sweep rotation, registered vs the IMU's
            R_reg = T_prev[:3, :3].T @ reg.T_target_source[:3, :3]
            disagreement = rotation_angle(R_imu.T @ R_reg)
            imu_angle, lidar_angle = rotation_angle(R_imu), rotation_angle(R_reg)
        degenerate = is_degenerate(reg.information, s.degenerate_ratio)
        return Verified(reg, aligned, disagreement, degenerate, imu_angle, lidar_angle)

    def run(
        self,
        source: Target,
        points: np.ndarray,
        target: Target,
        T_pred: np.ndarray,
        T_prev: np.ndarray,
        threshold_m: float,
        R_imu: np.ndarray | None = None,
    ) -> Outcome:
        """Register ``source`` (its raw ``points``) from ``T_pred``; recover if judged bad.

        ``T_prev`` is the previous sweep's pose (the no-motion guess); ``R_imu`` the IMU's
        rotation from the previous sweep to this one (None without IMU).
        """
        points = within_range(points, self.settings.reach_m)  # what the map can judge
        best = self._attempt(source, points, target, T_pred, threshold_m, T_prev, R_imu)
        if best is not None and self._passes(best):
            return self._done(Outcome(best, True, False, 1))
        if not self.settings.recovery:
            return self._done(Outcome(best, False, False, 1))
        attempts = 1
        guesses = self._guesses(T_pred, T_prev)
        if best is not None and best.aligned_fraction >= self.bar:
            guesses = guesses[:1]  # aligned well but the IMU disagrees: a turned guess will not help
        if self.failing >= 3:
            guesses = guesses[:1]  # a run of failures: the prediction itself is lost, turns cost
        for T_init in guesses:
            attempts += 1
            found = self._attempt(source, points, target, T_init, threshold_m, T_prev, R_imu)
            if found is None:
                continue
            if best is None or self._better(found, best):
                best = found
            if self._passes(found) and found.aligned_fraction >= self._typical():
                break  # as good as the recent sweeps: no need to try the rest
        if best is None or not self._passes(best):  # far off (after a gap): wide, then tight
            for T_init in (T_pred, T_prev):
                attempts += 2
                wide = self._attempt(source, points, target, T_init, 3.0 * threshold_m, T_prev, R_imu)
                if wide is None:
                    continue
                found = self._attempt(
                    source, points, target, wide.registration.T_target_source, threshold_m, T_prev, R_imu
                )
                if found is not None and (best is None or self._better(found, best)):
                    best = found
                if found is not None and self._passes(found):
                    break
        ok = best is not None and self._passes(best)
        return self._done(Outcome(best, ok, ok, attempts))

    def _typical(self) -> float:
        return float(np.median(self._history)) if self._history else 1.0

    def _done(self, outcome: Outcome) -> Outcome:
        self.failing = 0 if outcome.ok else self.failing + 1
        if outcome.ok:
            self._history = [*self._history[-(self.HISTORY - 1) :], outcome.verified.aligned_fraction]
        return outcome

    def _better(self, a: Verified, b: Verified) -> bool:
        """Passing the checks first, then the aligned fraction."""
        passes_a, passes_b = self._passes(a), self._passes(b)
        if passes_a != passes_b:
            return passes_a
        return a.aligned_fraction > b.aligned_fraction

    def _guesses(self, T_pred: np.ndarray, T_prev: np.ndarray) -> list[np.ndarray]:
        """Other starting poses, nearest the prediction first: no motion, then both turned."""
        s = self.settings
        steps = int(s.recovery_max_yaw_rad // s.recovery_yaw_step_rad) if s.recovery_yaw_step_rad > 0 else 0
        yaws = [sign * k * s.recovery_yaw_step_rad for k in range(1, steps + 1) for sign in (1, -1)]
        guesses = [T_prev]
        for yaw in yaws:
            guesses += [T_pred @ yaw_turn(yaw), T_prev @ yaw_turn(yaw)]
        return guesses


class ImuAgreement:
    """Watches the IMU's sweep-to-sweep rotations against the lidar's over the first sweeps and
    says once when they disagree: by a units factor (a gyro in deg/s turns 57 times too far),
    or on most sweeps (another clock, or a wrong lidar-IMU extrinsic)."""

    #: sweeps watched; rad, smaller registered turns say nothing about a scale
    WATCH = 30
    MIN_ANGLE_RAD = math.radians(0.5)

    def __init__(self) -> None:
        self.findings: list[str] = []
        self._ratios: list[float] = []
        self._seen = 0
        self._failed = 0

    def observe(self, verified: Verified | None, passed: bool) -> str | None:
        """Record one sweep; returns a finding the first time there is one."""
        if verified is None or math.isnan(verified.imu_angle_rad) or self._seen >= self.WATCH:
            return None
        self._seen += 1
        self._failed += not passed
        if verified.lidar_angle_rad > self.MIN_ANGLE_RAD:
            self._ratios.append(verified.imu_angle_rad / verified.lidar_angle_rad)
        finding = None
        if len(self._ratios) >= 8 and not self.findings:
            ratio = float(np.median(self._ratios))
            if 40.0 < ratio < 80.0:
                finding = (
                    f"the IMU turns {ratio:.1f} times as far as the lidar: the gyro looks like deg/s; "
                    f"set io.imu_gyro_scale: 0.0174533"
                )
        persistent = self._seen == self.WATCH and self._failed > self.WATCH // 2
        if finding is None and persistent and not self.findings:
            finding = (
                f"the IMU's rotation disagrees with the lidar's on {self._failed} of the first "
                f"{self.WATCH} sweeps: check io.imu_time_offset_s, the lidar-IMU extrinsic "
                "(/tf_static) and the gyro's units"
            )
        if finding is not None:
            self.findings.append(finding)
        return finding
