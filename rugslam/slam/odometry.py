"""The LiDAR-inertial odometry loop: one call of :meth:`Odometry.process` per sweep.

Per sweep, as LIO-SAM and KISS-ICP do it:

1. **predict** the lidar pose at the sweep's start: IMU preintegration from the last keyframe
   state (pose, velocity, bias from the graph) gives the motion since the previous sweep, which
   is applied to the previous sweep's estimate (without IMU: constant velocity);
2. **deskew** the sweep with the IMU at each point's own time, to the lidar frame at its start;
3. **register** the deskewed, downsampled sweep to the local map (small_gicp), starting from the
   prediction, with KISS-ICP's adaptive correspondence threshold;
4. at a **keyframe** (1 m / 0.2 rad / a few seconds): add a state to the iSAM2 graph with a
   CombinedImuFactor and a lidar BetweenFactorPose3 (information from the registration's
   Hessian), look for a loop closure, and add the keyframe's points to the local map.

Graph states are the IMU's: ``X(i) = T_map_imu``, ``V(i)`` its velocity in the map (m/s),
``B(i)`` its bias; lidar measurements are moved onto them through the extrinsic
``T_imu_lidar`` (poses and their information, by the adjoint). Integrating in the IMU's own
frame matters: GTSAM's ``body_P_sensor`` lever-arm correction omits the angular-acceleration
term, and a vibrating robot with the IMU 0.6 m from the lidar makes that term metres per
second squared (on the simulator, states in the lidar frame doubled the ATE). The
map frame is gravity-aligned (z up), its origin and yaw those of the lidar at the first sweep;
roll and pitch come from the first IMU samples. A sweep whose registration fails (too few
points, no convergence, too few inliers) keeps the IMU prediction and is marked in its
:class:`SweepResult`.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from rugslam.errors import RugslamError
from rugslam.factors import imu as imu_factors
from rugslam.factors.isam import Isam
from rugslam.factors.lidar import between_factor, pose_prior
from rugslam.slam.deskew import DeskewError, NoPointTimeWarning, SweepMotion, column_times, imu_motion
from rugslam.slam.keyframes import Keyframe, KeyframePolicy, Keyframes, rotation_angle
from rugslam.slam.localmap import LocalMap, first_per_voxel, voxel_keys
from rugslam.slam.loop_closure import LoopClosure, LoopDetector
from rugslam.slam.registration import (
    AdaptiveThreshold,
    Registration,
    RegistrationError,
    RegistrationSettings,
    Target,
    register,
)
from rugslam.types import NS_PER_S, Frame, ImuSamples, Sweep, Trajectory

if TYPE_CHECKING:
    from rugslam.config import SlamConfig

log = logging.getLogger(__name__)

#: Registration needs at least this many points in a sweep (fewer: the IMU carries the pose).
MIN_POINTS = 50


class OdometryError(RugslamError):
    """The odometry cannot use this input (e.g. sweeps out of order, no IMU when required)."""


@dataclass(frozen=True)
class SweepResult:
    """What the loop made of one sweep."""

    index: int
    stamp_ns: int
    T_map_lidar: np.ndarray  # (4, 4) at the sweep start, as estimated when it was processed
    keyframe: bool
    registered: bool  # False: no registration, or it failed; the pose is the IMU prediction
    num_points: int  # valid points in the sweep
    num_source: int  # points registered (after downsampling)
    inlier_fraction: float
    timing_ms: dict[str, float] = field(default_factory=dict)  # deskew, registration, graph, map


@dataclass
class _Sweep:
    """A processed sweep's pose relative to its keyframe (so loop closures move it too) and its
    motion over the sweep (IMU-rate poses for pose_at)."""

    stamp_ns: int
    keyframe: int
    T_kf_lidar: np.ndarray
    motion: SweepMotion


@dataclass
class _NavState:
    """The graph's latest keyframe state (the IMU's), the start of IMU propagation."""

    T_map_imu: np.ndarray
    velocity: np.ndarray
    bias: gtsam.imuBias.ConstantBias


def _timer() -> float:
    return time.perf_counter() * 1e3


class Odometry:
    """LiDAR-inertial odometry on an iSAM2 factor graph.

    ``slam`` is the config's ``slam`` section; ``T_imu_lidar`` the lidar's pose in the IMU frame
    (from /tf_static); ``use_imu=False`` runs lidar-only (constant-velocity prediction).
    """

    def __init__(self, slam: SlamConfig, T_imu_lidar: np.ndarray | None = None, use_imu: bool = True):
        self.slam = slam
        self.use_imu = use_imu
        self.T_imu_lidar = np.eye(4) if T_imu_lidar is None else np.asarray(T_imu_lidar, dtype=np.float64)
        self.T_lidar_imu = np.linalg.inv(self.T_imu_lidar)
        self._adjoint = gtsam.Pose3(self.T_imu_lidar).AdjointMap()  # lidar tangent -> IMU tangent
        self.settings = RegistrationSettings.from_config(slam)
        # the sweep is registered coarser than the map it is registered to (KISS-ICP does so too):
        # fewer source points make registration several times faster for little accuracy
        self.source_settings = replace(self.settings, method="gicp", voxel_m=slam.source_voxel_m)
        # Without IMU the motion within a sweep is unknown: the previous sweep's motion is a poor
        # guess on a vibrating robot (a 5 Hz roll flips sign from one sweep to the next), and
        # deskewing with it feeds its error back into the next prediction. On the simulator that
        # loop diverged while the raw sweeps gave 2 cm ATE, so lidar-only runs do not deskew.
        self._deskews = slam.deskew and use_imu
        self.params = imu_factors.preintegration_params(slam)
        self.policy = KeyframePolicy(
            slam.keyframe_distance_m, slam.keyframe_angle_rad, slam.keyframe_max_interval_s
        )
        self.threshold = AdaptiveThreshold(
            slam.initial_threshold_m, slam.min_motion_m, slam.max_range_m, floor_m=self.settings.voxel_m
        )
        self.loops = LoopDetector(
            self.settings, slam.loop_radius_m, slam.loop_min_age_s, slam.loop_min_inlier_fraction
        )
        self.isam = Isam()
        self._keyframes = Keyframes()
        self._local = LocalMap(slam.map_voxel_m, slam.map_points_per_voxel, slam.map_radius_m)
        self._target: Target | None = None
        self._sweeps: list[_Sweep] = []
        self._mapped_at: dict[int, np.ndarray] = {}  # keyframe -> its position when put in the map
        self.loop_closures: list[LoopClosure] = []
        # propagation state
        self._nav: _NavState | None = None
        self._pim: gtsam.PreintegratedCombinedMeasurements | None = None
        self._pim_end_ns = 0
        self._last_imu: ImuSamples | None = None  # the newest sample seen, bridging gaps
        self._T_prev = np.eye(4)  # estimate at the previous sweep
        self._T_prev_imu = np.eye(4)  # IMU prediction at the previous sweep
        self._v_prev = np.zeros(3)
        self._delta_prev = np.eye(4)  # previous sweep-to-sweep motion (constant-velocity model)
        self._period_s = 0.1

    # -- the loop ----------------------------------------------------------------------

    def process(self, frame: Frame) -> SweepResult:
        """Estimate the lidar pose at ``frame.sweep``'s start; returns what was done."""
        sweep = frame.sweep
        if self._sweeps and sweep.stamp_ns <= self._sweeps[-1].stamp_ns:
            raise OdometryError(f"sweep at {sweep.stamp_ns} ns is not after the previous one")
        t0 = _timer()
        xyz, times, num_points = self._valid_points(sweep)
        imu = self._imu_window(frame.imu) if self.use_imu else ImuSamples.empty()
        if self._nav is None:
            self._initialize(sweep.stamp_ns, imu)
            T_pred = self._nav.T_map_imu @ self.T_imu_lidar
            v_pred, T_imu = self._nav.velocity, T_pred
        else:
            self._period_s = (sweep.stamp_ns - self._sweeps[-1].stamp_ns) / NS_PER_S
            T_pred, v_pred, T_imu = self._predict(sweep.stamp_ns, imu)

        # deskew: all points to the lidar frame at the sweep start
        motion = self._motion(sweep, imu, T_pred, v_pred, times)
        source = motion.apply(xyz, times) if len(xyz) and self._deskews else xyz
        t1 = _timer()

        reg = self._register(source, T_pred)
        T = reg.T_target_source if reg is not None else T_pred
        if reg is not None:
            self.threshold.update(T_pred, T)
        t2 = _timer()

        keyframe = self._is_keyframe(sweep.stamp_ns, T, reg, len(source))
        t3 = t4 = t2
        if keyframe:
            T, v_pred = self._add_keyframe(sweep, T, v_pred, reg, motion)
            t3 = _timer()
            self._update_map()
            t4 = _timer()
        self._remember(sweep.stamp_ns, T, T_imu if not keyframe else T, v_pred, motion)
        return SweepResult(
            index=len(self._sweeps) - 1,
            stamp_ns=sweep.stamp_ns,
            T_map_lidar=T.copy(),
            keyframe=keyframe,
            registered=reg is not None,
            num_points=num_points,
            num_source=len(source),
            inlier_fraction=reg.inlier_fraction if reg is not None else 0.0,
            timing_ms={"deskew": t1 - t0, "registration": t2 - t1, "graph": t3 - t2, "map": t4 - t3},
        )

    # -- steps -------------------------------------------------------------------------

    def _timed_points(self, sweep: Sweep) -> tuple[np.ndarray, np.ndarray]:
        """The sweep's finite points within the range limits and their times (s after the
        start; from the column angle, with a warning, when the sweep has no time field)."""
        xyz = np.asarray(sweep.xyz, dtype=np.float64)
        r2 = np.einsum("ij,ij->i", xyz, xyz)  # NaN for a NaN point, so the range test drops it
        ok = (r2 >= self.slam.min_range_m**2) & (r2 <= self.slam.max_range_m**2)
        if sweep.time is None:
            if len(xyz):
                warnings.warn(
                    "sweep has no per-point time field: timing points by their column angle",
                    NoPointTimeWarning,
                    stacklevel=4,
                )
            return xyz[ok], column_times(xyz[ok], self._period_s) if ok.any() else np.zeros(0)
        times = np.asarray(sweep.time, dtype=np.float64)
        ok &= np.isfinite(times)
        return xyz[ok], times[ok]

    def _valid_points(self, sweep: Sweep) -> tuple[np.ndarray, np.ndarray, int]:
        """Valid points downsampled to one per registration voxel (before deskewing: the kept
        points keep their own times), their times (s), and the number of valid points."""
        xyz, times = self._timed_points(sweep)
        keep = _one_per_voxel(xyz, self.source_settings.voxel_m)
        return xyz[keep], times[keep], len(xyz)

    def _imu_window(self, imu: ImuSamples) -> ImuSamples:
        """This frame's finite samples, with the newest earlier sample in front, so a gap (or a
        frame with no samples) is bridged by holding the last reading."""
        ok = np.all(np.isfinite(imu.angular_velocity), axis=1) & np.all(
            np.isfinite(imu.linear_acceleration), axis=1
        )
        parts = [imu.stamps_ns[ok]], [imu.angular_velocity[ok]], [imu.linear_acceleration[ok]]
        if self._last_imu is not None:
            for part, value in zip(parts, self._last_imu_parts(), strict=True):
                part.insert(0, value)
        stamps, gyro, acc = (np.concatenate(p) for p in parts)
        stamps, first = np.unique(stamps, return_index=True)  # sorted, repeated stamps dropped
        window = ImuSamples(stamps.astype(np.int64), gyro[first], acc[first], imu.frame_id)
        if len(window):
            gaps = np.diff(window.stamps_ns) / NS_PER_S
            if len(gaps) and gaps.max() > self.slam.imu_max_gap_s:
                log.warning("IMU gap of %.3f s: holding the last reading across it", gaps.max())
            last = len(window) - 1
            self._last_imu = ImuSamples(
                window.stamps_ns[last:], window.angular_velocity[last:], window.linear_acceleration[last:]
            )
        return window

    def _last_imu_parts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        last = self._last_imu
        return last.stamps_ns, last.angular_velocity, last.linear_acceleration

    def _initialize(self, stamp_ns: int, imu: ImuSamples) -> None:
        """First state: at the origin, gravity-aligned from the first IMU samples (yaw 0)."""
        R_map_lidar = np.eye(3)
        if self.use_imu and len(imu):
            R_map_imu = imu_factors.gravity_aligned_rotation(imu.linear_acceleration)
            R_map_lidar = R_map_imu @ self.T_imu_lidar[:3, :3]
        T0 = np.eye(4)
        T0[:3, :3] = R_map_lidar
        X0 = T0 @ self.T_lidar_imu
        rp = self.slam.initial_rp_sigma_rad
        # the body-frame rotation sigmas stand in for roll/pitch/yaw: yaw and position are gauge
        self.isam.add(pose_prior(0, X0, np.array([rp, rp, 1e-3]), np.full(3, 1e-3)))
        self.isam.insert(X(0), gtsam.Pose3(X0))
        bias = gtsam.imuBias.ConstantBias()
        if self.use_imu:
            sigma_v = gtsam.noiseModel.Isotropic.Sigma(3, self.slam.initial_velocity_sigma_mps)
            self.isam.add(gtsam.PriorFactorVector(V(0), np.zeros(3), sigma_v))
            self.isam.add(imu_factors.bias_prior(0, self.slam, bias))
            self.isam.insert(V(0), np.zeros(3))
            self.isam.insert(B(0), bias)
        self._nav = _NavState(X0, np.zeros(3), bias)
        self._T_prev = self._T_prev_imu = T0
        self._reset_preintegration(stamp_ns)

    def _reset_preintegration(self, stamp_ns: int) -> None:
        self._pim = gtsam.PreintegratedCombinedMeasurements(self.params, self._nav.bias)
        self._pim_end_ns = stamp_ns

    def _predict(self, stamp_ns: int, imu: ImuSamples) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T_map_lidar, v_map, T_imu) predicted at ``stamp_ns``; T_imu is the pure IMU
        propagation from the keyframe, before the registration corrections are applied."""
        if not self.use_imu or len(imu) == 0:
            T_pred = self._T_prev @ self._delta_prev
            return T_pred, self._v_prev, T_pred
        imu_factors.integrate(self._pim, imu, self._pim_end_ns, stamp_ns)
        self._pim_end_ns = stamp_ns
        nav = self._nav
        T_map_imu, v = imu_factors.predict(self._pim, nav.T_map_imu, nav.velocity, nav.bias)
        T_imu = T_map_imu @ self.T_imu_lidar
        # the IMU's motion since the previous sweep, applied to that sweep's estimate: the
        # registration corrections made since the keyframe are kept
        return self._T_prev @ np.linalg.inv(self._T_prev_imu) @ T_imu, v, T_imu

    def _motion(
        self, sweep: Sweep, imu: ImuSamples, T_pred: np.ndarray, v_pred: np.ndarray, times: np.ndarray
    ) -> SweepMotion:
        """The lidar's motion over the sweep, in its start frame (IMU, else constant velocity)."""
        duration_s = max(float(times.max()) if len(times) else 0.0, self._period_s)
        end_ns = sweep.stamp_ns + int(round(duration_s * NS_PER_S))
        if self.use_imu and len(imu):
            try:
                R_map_imu = T_pred[:3, :3] @ self.T_lidar_imu[:3, :3]
                motion = imu_motion(
                    imu, sweep.stamp_ns, end_ns, self.params, R_map_imu, v_pred, self._nav.bias
                )
                # the IMU's motion, seen from the lidar: T_lidar_imu T_start_t T_imu_lidar
                return SweepMotion(motion.times_s, self.T_lidar_imu @ motion.T_start_t @ self.T_imu_lidar)
            except DeskewError:
                pass
        delta = self._delta_prev if self._sweeps else np.eye(4)
        return SweepMotion.constant_velocity(delta, self._period_s)

    def _register(self, source: np.ndarray, T_pred: np.ndarray) -> Registration | None:
        """Registration of the deskewed sweep to the local map; None when it fails."""
        if self._target is None or len(source) < MIN_POINTS:
            return None
        try:
            prepared = Target(source, self.source_settings, downsample=False)  # already one per voxel
            reg = register(prepared, self._target, T_pred, self.threshold.value_m)
        except RegistrationError as exc:
            log.warning("registration failed (%s): keeping the IMU prediction", exc)
            return None
        # a registration that ran out of iterations still moved towards the optimum: only too
        # few correspondences (a wrong place, a degenerate sweep) make it a failure
        if reg.inlier_fraction < self.slam.registration_min_inlier_fraction:
            log.warning("registration rejected (inliers %.2f): keeping the prediction", reg.inlier_fraction)
            return None
        return reg

    def _add_keyframe(
        self,
        sweep: Sweep,
        T: np.ndarray,
        v: np.ndarray,
        reg: Registration | None,
        motion: SweepMotion,
    ) -> tuple[np.ndarray, np.ndarray]:
        """A new graph state at this sweep; returns its optimised pose and velocity."""
        points, map_points = self._keyframe_clouds(sweep, motion)
        if not self._keyframes:  # the first keyframe is the prior's state X(0)
            self._keyframes.append(Keyframe(0, sweep.stamp_ns, T, points, map_points))
            return T, v
        i, j = self._keyframes.last.index, len(self._keyframes)
        self.isam.insert(X(j), gtsam.Pose3(T @ self.T_lidar_imu))
        T_i_j = np.linalg.inv(self._keyframes.last.T_map_lidar) @ T
        if reg is not None:
            self.isam.add(self._lidar_factor(i, j, T_i_j, reg.information))
        elif not self.use_imu:  # nothing else ties this state: a loose constant-velocity guess
            self.isam.add(self._lidar_factor(i, j, T_i_j, np.diag([0.1**-2] * 3 + [1.0**-2] * 3)))
        if self.use_imu:
            self.isam.insert(V(j), np.asarray(v, dtype=np.float64))
            self.isam.insert(B(j), self._nav.bias)
            self.isam.add(imu_factors.imu_factor(i, j, self._pim))
        self.isam.update()
        self._keyframes.append(Keyframe(j, sweep.stamp_ns, T, points, map_points))
        loop = self.loops.detect(self._keyframes, j)
        if loop is not None:
            log.info("loop closure: keyframe %d to %d (inliers %.2f)", j, loop.i, loop.inlier_fraction)
            self.isam.add(self._lidar_factor(loop.i, j, loop.T_i_j, loop.information, self.slam.loop_huber_k))
            self.isam.update(extra_iterations=2)
            self.loop_closures.append(loop)
        for kf in self._keyframes:
            kf.T_map_lidar = self.isam.pose(kf.index) @ self.T_imu_lidar
        T_opt = self._keyframes.last.T_map_lidar
        if self.use_imu:
            self._nav = _NavState(self.isam.pose(j), self.isam.velocity(j), self.isam.bias(j))
        else:
            self._nav = _NavState(self.isam.pose(j), np.zeros(3), self._nav.bias)
        self._reset_preintegration(sweep.stamp_ns)
        if self._map_moved_m() > self.slam.map_rebuild_m:
            self._rebuild_local_map()
        return T_opt, self._nav.velocity if self.use_imu else v

    def _lidar_factor(
        self, i: int, j: int, T_i_j: np.ndarray, information: np.ndarray, huber_k: float | None = None
    ):
        """Between factor on the IMU states X(i), X(j) from a lidar measurement of T_i_j.

        X = T_map_lidar T_lidar_imu, so the IMU-frame relative pose is T_imu_lidar T_i_j
        T_lidar_imu, and a right perturbation xi of the lidar pose is Ad(T_imu_lidar) xi of the
        IMU pose: the information becomes Ad^-T info Ad^-1.
        """
        A_inv = np.linalg.inv(self._adjoint)
        info = A_inv.T @ information @ A_inv
        T = self.T_imu_lidar @ T_i_j @ self.T_lidar_imu
        return between_factor(i, j, T, 0.5 * (info + info.T), huber_k)

    def _keyframe_clouds(self, sweep: Sweep, motion: SweepMotion) -> tuple[np.ndarray, np.ndarray]:
        """A keyframe's deskewed sweep at the local map's resolution (registration targets) and
        at the export resolution (map.pcd), both float32 in its lidar frame."""
        xyz, times = self._timed_points(sweep)
        keep = _one_per_voxel(xyz, self.slam.map_export_voxel_m)
        xyz, times = xyz[keep], times[keep]
        if len(xyz) and self._deskews:
            xyz = motion.apply(xyz, times)
        coarse = xyz[_one_per_voxel(xyz, self.settings.voxel_m)]
        return coarse.astype(np.float32), xyz.astype(np.float32)

    def _map_moved_m(self) -> float:
        """m, how far the optimisation moved the keyframes from where the local map has them."""
        if not self._mapped_at:
            return 0.0
        indices = list(self._mapped_at)
        now = np.array([self._keyframes[i].position for i in indices])
        return float(np.max(np.linalg.norm(now - np.array(list(self._mapped_at.values())), axis=1)))

    def _update_map(self) -> None:
        """Add the newest keyframe to the local map and rebuild the registration target."""
        kf = self._keyframes.last
        self._local.add(kf.points_in_map(), kf.position)
        self._mapped_at[kf.index] = kf.position.copy()
        self._target = Target(self._local.points, self.settings) if len(self._local) >= MIN_POINTS else None

    def _rebuild_local_map(self) -> None:
        """The local map again from the keyframes' current poses, after the graph moved them
        (a loop closure, or the IMU refining the gravity direction): a map left where the old
        estimates put it would drag the next registrations after it, e.g. tilted."""
        self._local = LocalMap(self.slam.map_voxel_m, self.slam.map_points_per_voxel, self.slam.map_radius_m)
        position = self._keyframes.last.position
        newest = self._keyframes.last.index  # _update_map adds it next
        near = [i for i in sorted(self._keyframes.within(position, self.slam.map_radius_m)) if i != newest]
        self._local.add(self._keyframes.submap(near), position)  # oldest first: they win full voxels
        self._mapped_at = {i: self._keyframes[i].position.copy() for i in near}

    def _is_keyframe(self, stamp_ns: int, T: np.ndarray, reg: Registration | None, num_source: int) -> bool:
        if not self._keyframes:
            return True  # the first sweep is X(0), the state the prior holds
        if num_source < MIN_POINTS:
            return False
        if self._target is None:
            return True  # no map yet (empty first sweeps): this sweep starts it
        last = self._keyframes.last
        return reg is not None and self.policy.is_keyframe(last.T_map_lidar, T, stamp_ns - last.stamp_ns)

    def _remember(
        self, stamp_ns: int, T: np.ndarray, T_imu: np.ndarray, v: np.ndarray, motion: SweepMotion
    ) -> None:
        """Keep the sweep's pose (relative to its keyframe) and the state the next prediction
        starts from."""
        kf = self._keyframes.last
        self._sweeps.append(_Sweep(stamp_ns, kf.index, np.linalg.inv(kf.T_map_lidar) @ T, motion))
        self._delta_prev = np.linalg.inv(self._T_prev) @ T
        self._T_prev = T
        self._T_prev_imu = T_imu
        self._v_prev = v

    # -- queries -----------------------------------------------------------------------

    def _pose_of(self, s: _Sweep) -> np.ndarray:
        return self._keyframes[s.keyframe].T_map_lidar @ s.T_kf_lidar

    def trajectory(self) -> Trajectory:
        """T_map_lidar at every sweep start, with the latest (loop-corrected) keyframe poses."""
        if not self._sweeps:
            return Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4)))
        return Trajectory(
            np.array([s.stamp_ns for s in self._sweeps], np.int64),
            np.stack([self._pose_of(s) for s in self._sweeps]),
        )

    def keyframes(self) -> Trajectory:
        """T_map_lidar of every keyframe (optimised)."""
        return Trajectory(
            np.array([k.stamp_ns for k in self._keyframes], np.int64),
            np.array([k.T_map_lidar for k in self._keyframes]).reshape(-1, 4, 4),
        )

    @property
    def keyframe_list(self) -> Keyframes:
        return self._keyframes

    def pose_at(self, stamp_ns: int) -> np.ndarray:
        """T_map_lidar at any stamp from the first sweep's start to the end of the last one.

        Inside a sweep, the IMU-rate motion over it; between the end of a sweep's motion and the
        next sweep's start, interpolated (Slerp / linear).
        """
        if not self._sweeps:
            raise OdometryError("no pose yet: no sweep has been processed")
        stamps = np.array([s.stamp_ns for s in self._sweeps], np.int64)
        k = int(np.searchsorted(stamps, stamp_ns, side="right")) - 1
        last = self._sweeps[-1]
        end_ns = last.stamp_ns + int(round(last.motion.times_s[-1] * NS_PER_S))
        if k < 0 or stamp_ns > end_ns:
            raise OdometryError(f"no pose at {stamp_ns} ns: the estimate covers [{stamps[0]}, {end_ns}] ns")
        s = self._sweeps[k]
        dt_s = (stamp_ns - s.stamp_ns) / NS_PER_S
        T_k = self._pose_of(s)
        if dt_s <= s.motion.times_s[-1] or k == len(self._sweeps) - 1:
            return T_k @ _motion_pose(s.motion, dt_s)
        T_a = T_k @ s.motion.T_start_t[-1]
        nxt = self._sweeps[k + 1]
        span = (nxt.stamp_ns - s.stamp_ns) / NS_PER_S - s.motion.times_s[-1]
        alpha = (dt_s - s.motion.times_s[-1]) / span if span > 0 else 1.0
        return _interpolate(T_a, self._pose_of(nxt), alpha)


def _one_per_voxel(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """Boolean mask keeping the first point of each voxel."""
    if len(xyz) == 0:
        return np.zeros(0, bool)
    return first_per_voxel(voxel_keys(xyz, voxel_m), 1)


def _motion_pose(motion: SweepMotion, t_s: float) -> np.ndarray:
    """T_start_t of a sweep motion at ``t_s`` (held outside its span)."""
    times = motion.times_s
    t = float(np.clip(t_s, times[0], times[-1]))
    k = min(int(np.searchsorted(times, t, side="right")) - 1, len(times) - 2)
    alpha = (t - times[k]) / (times[k + 1] - times[k])
    return _interpolate(motion.T_start_t[k], motion.T_start_t[k + 1], alpha)


def _interpolate(T_a: np.ndarray, T_b: np.ndarray, alpha: float) -> np.ndarray:
    """Pose between ``T_a`` (alpha 0) and ``T_b`` (alpha 1): Slerp rotation, linear translation."""
    dR = T_a[:3, :3].T @ T_b[:3, :3]
    angle = rotation_angle(dR)
    T = np.eye(4)
    if angle > 1e-12:
        w = gtsam.Rot3.Logmap(gtsam.Rot3(dR))
        T[:3, :3] = T_a[:3, :3] @ gtsam.Rot3.Expmap(alpha * np.asarray(w)).matrix()
    else:
        T[:3, :3] = T_a[:3, :3]
    T[:3, 3] = (1 - alpha) * T_a[:3, 3] + alpha * T_b[:3, 3]
    return T
