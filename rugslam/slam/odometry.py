"""The odometry front end: one call per sweep predicts, deskews, registers and picks keyframes.

Per sweep, as LIO-SAM and KISS-ICP do it:

1. **predict** the lidar pose at the sweep's start: IMU preintegration from the last keyframe
   state (pose, velocity, bias from the graph) gives the motion since the previous sweep, which
   is applied to the previous sweep's estimate (without IMU: constant velocity);
2. **deskew** the sweep with the IMU at each point's own time, to the lidar frame at its start;
3. **register** the deskewed, downsampled sweep to the local map (small_gicp), starting from the
   prediction, with KISS-ICP's adaptive correspondence threshold;
4. decide whether the sweep is a **keyframe** (1 m / 0.2 rad / a few seconds); if so, queue a
   state with a CombinedImuFactor and a lidar BetweenFactorPose3 (information from the
   registration's Hessian) in the back end, :class:`rugslam.slam.graph.LioGraph`.

:meth:`Odometry.estimate` does 1-4 and returns a :class:`SweepEstimate`; the caller solves the
graph (``graph.update()``, after other stages added their factors) and hands the estimate to
:meth:`Odometry.commit`, which reads the optimised pose, looks for a loop closure, refreshes
the keyframes the solve moved and adds the keyframe to the local map. :meth:`Odometry.process`
is the three in a row, for odometry alone.

The map frame is gravity-aligned (z up), its origin and yaw those of the lidar at the first
sweep; roll and pitch come from the first IMU samples. A sweep whose registration fails (too
few points, no convergence, too few inliers) keeps the IMU prediction and is marked in its
:class:`SweepResult`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import gtsam
import numpy as np

from rugslam.errors import RugslamError
from rugslam.factors import imu as imu_factors
from rugslam.geometry import (
    interpolate_pose,
    one_per_voxel,
    points_in_any_box,
    transform_boxes,
    within_range,
)
from rugslam.slam.deskew import DeskewError, SweepMotion, column_times, imu_motion, looks_spinning
from rugslam.slam.graph import LOOSE_TIE_INFORMATION, LioGraph, NavState
from rugslam.slam.imu_bridge import ImuBridge
from rugslam.slam.keyframes import Keyframe, KeyframePolicy, Keyframes
from rugslam.slam.localmap import LocalMap
from rugslam.slam.loop_closure import LoopClosure, LoopDetector
from rugslam.slam.preparation import PreparedFrame, PreparedSweep, prepare_sweep, valid_points
from rugslam.slam.registration import (
    AdaptiveThreshold,
    Registration,
    RegistrationError,
    RegistrationSettings,
    Target,
)
from rugslam.slam.verification import CheckSettings, ImuAgreement, Outcome, Verifier
from rugslam.slam.voxel_target import CloudCache, VoxelTarget
from rugslam.types import NS_PER_S, Frame, ImuSamples, Sweep, Trajectory

if TYPE_CHECKING:
    from rugslam.config import SlamConfig

log = logging.getLogger(__name__)

#: Registration needs at least this many points in a sweep (fewer: the IMU carries the pose).
MIN_POINTS = 50

#: The stages of :attr:`SweepResult.timing_ms`, in the order they run.
STAGES = ("deskew", "registration", "graph", "map")


class OdometryError(RugslamError):
    """The odometry cannot use this input (e.g. sweeps out of order, no IMU when required)."""


@dataclass(frozen=True)
class SweepResult:
    """What the odometry made of one sweep (light: no points; kept for the whole run)."""

    index: int
    stamp_ns: int
    T_map_lidar: np.ndarray  # (4, 4) at the sweep start, as estimated when it was processed
    keyframe: bool
    registered: bool  # False: no registration, or it failed; the pose is the IMU prediction
    num_points: int  # valid points in the sweep
    num_source: int  # points registered (after downsampling)
    inlier_fraction: float
    timing_ms: dict[str, float] = field(default_factory=dict)  # see STAGES
    aligned_fraction: float = 0.0  # 0..1, the evidence registration was judged by (verification)
    recovered: bool = False  # the prediction's registration failed; another starting guess passed
    degenerate: bool = False  # a translation direction was barely constrained


@dataclass
class SweepPrediction:
    """A sweep between :meth:`Odometry.predict` and :meth:`Odometry.register`: its predicted
    pose and its motion over the sweep, so its deskewed points are known before it registers
    (what the pipeline's detection starts from while registration runs)."""

    sweep: Sweep
    prepared: PreparedSweep  # its usable points and their times
    imu_live: bool  # IMU samples covered this sweep
    deskewed: bool  # whether the motion is applied to the points (IMU runs)
    T_pred: np.ndarray  # (4, 4) predicted pose in map
    v_pred: np.ndarray  # (3,) m/s, map
    T_imu: np.ndarray  # (4, 4) the pure IMU prediction
    xyz_reg: np.ndarray  # (R, 3) m, the points registration and the local map see (movers out)
    times_reg: np.ndarray  # (R,) s after the sweep start, of those
    motion: SweepMotion
    source: np.ndarray  # (S, 3) m, the registered points, deskewed
    timing_ms: dict[str, float] = field(default_factory=dict)

    def deskew_inputs(self) -> tuple[np.ndarray, np.ndarray, SweepMotion | None]:
        """What :func:`deskewed` makes the sweep's full-resolution points of (another process
        may, meanwhile: :meth:`SweepEstimate.use_points` takes them): the valid points (V, 3) m,
        their times (V,) s, the motion (None: not deskewed)."""
        return self.prepared.xyz, self.prepared.times_s, self.motion if self.deskewed else None


def deskewed(xyz: np.ndarray, times_s: np.ndarray, motion: SweepMotion | None) -> np.ndarray:
    """Points (N, 3) m at their times (N,) s moved to the lidar frame at the sweep start by
    ``motion`` (None, or no points: as they are)."""
    return motion.apply(xyz, times_s) if motion is not None and len(xyz) else xyz


@dataclass
class SweepEstimate:
    """The front end's work on one sweep, between :meth:`Odometry.estimate` and :meth:`Odometry.commit`.

    ``valid`` marks the input points the odometry uses (finite, within the range limits, and
    timed); ``times_s`` are their times after the sweep start; ``motion`` is the lidar's motion
    over the sweep in its start frame. ``solve`` says a graph state was queued that the caller
    must solve (``graph.update()``) before committing.
    """

    sweep: Sweep
    valid: np.ndarray  # (N,) bool over the input points
    times_s: np.ndarray  # (V,) s after the sweep start, of the valid points
    motion: SweepMotion
    deskewed: bool  # whether the motion is applied to the points (IMU runs)
    T_map_lidar: np.ndarray  # (4, 4) registered (or predicted) pose, before the solve
    T_imu: np.ndarray  # (4, 4) the pure IMU prediction
    velocity: np.ndarray  # (3,) m/s, map
    registration: Registration | None
    outcome: Outcome | None  # the verification's evidence (None: nothing to register to)
    keyframe: bool
    solve: bool
    num_source: int
    cloud: np.ndarray | None  # a keyframe's points at the registration resolution
    timing_ms: dict[str, float] = field(default_factory=dict)
    _points: np.ndarray | None = field(default=None, repr=False)

    def points(self) -> np.ndarray:
        """(V, 3) the valid points, deskewed when the odometry deskews, in the lidar frame at
        the sweep start (full resolution; computed on first use, then kept)."""
        if self._points is None:
            xyz = np.asarray(self.sweep.xyz, dtype=np.float64)[self.valid]
            self._points = deskewed(xyz, self.times_s, self.motion if self.deskewed else None)
        return self._points

    def use_points(self, points: np.ndarray) -> None:
        """Take :meth:`points` made elsewhere (another process's :func:`deskewed` of the sweep's
        :meth:`SweepPrediction.deskew_inputs`) instead of deskewing here."""
        self._points = points


@dataclass
class _Sweep:
    """A processed sweep's pose relative to its keyframe (so loop closures move it too) and its
    motion over the sweep (IMU-rate poses for pose_at)."""

    stamp_ns: int
    keyframe: int
    T_kf_lidar: np.ndarray
    motion: SweepMotion


def _timer() -> float:
    return time.perf_counter() * 1e3


class Odometry:
    """LiDAR-inertial odometry front end over a :class:`LioGraph` back end.

    ``slam`` is the config's ``slam`` section; ``T_imu_lidar`` the lidar's pose in the IMU frame
    (from /tf_static); ``use_imu=False`` runs lidar-only (constant-velocity prediction). The
    graph is built here unless one is given (a pipeline that shares it with other stages).
    """

    def __init__(
        self,
        slam: SlamConfig,
        T_imu_lidar: np.ndarray | None = None,
        use_imu: bool = True,
        graph: LioGraph | None = None,
    ):
        self.slam = slam
        self.use_imu = use_imu
        self.T_imu_lidar = np.eye(4) if T_imu_lidar is None else np.asarray(T_imu_lidar, dtype=np.float64)
        self.T_lidar_imu = np.linalg.inv(self.T_imu_lidar)
        self.graph = graph if graph is not None else LioGraph(slam, self.T_imu_lidar, use_imu)
        self.params = self.graph.params
        self.settings = RegistrationSettings.from_config(slam)
        # the sweep is registered coarser than the map it is registered to (KISS-ICP does so too):
        # fewer source points make registration several times faster for little accuracy
        self.source_settings = replace(self.settings, method="gicp", voxel_m=slam.source_voxel_m)
        # Without IMU the motion within a sweep is unknown: the previous sweep's motion is a poor
        # guess on a vibrating robot (a 5 Hz roll flips sign from one sweep to the next), and
        # deskewing with it feeds its error back into the next prediction. On the simulator that
        # loop diverged while the raw sweeps gave 2 cm ATE, so lidar-only runs do not deskew.
        self._deskews = slam.deskew and use_imu
        self.policy = KeyframePolicy(
            slam.keyframe_distance_m, slam.keyframe_angle_rad, slam.keyframe_max_interval_s
        )
        self.threshold = AdaptiveThreshold(
            slam.initial_threshold_m,
            slam.min_motion_m,
            slam.max_range_m,
            floor_m=self.settings.voxel_m,
            ceiling_m=slam.registration_max_threshold_m,
        )
        self.verifier = Verifier(CheckSettings.from_config(slam))
        self.imu_agreement = ImuAgreement()
        self.loops = LoopDetector(
            self.settings, slam.loop_radius_m, slam.loop_min_age_s, slam.loop_min_inlier_fraction
        )
        self._keyframes = Keyframes()
        self._local = LocalMap(slam.map_voxel_m, slam.map_points_per_voxel, slam.map_radius_m)
        # VGICP: the target is a voxel map that keyframes are inserted into (never rebuilt per
        # keyframe); a voxel no keyframe of the last map_radius_m of travel touched is dropped.
        # GICP: the target is rebuilt from the local map at every keyframe (the older way).
        self._horizon = max(1, math.ceil(slam.map_radius_m / slam.keyframe_distance_m))
        # the last horizon's keyframes' clouds with covariances: what a voxel-map rebuild re-inserts
        self._clouds = CloudCache(self._horizon + 1)
        self._voxels = self._voxel_target() if self.settings.method == "vgicp" else None
        self._target: Target | VoxelTarget | None = None
        self._unbuilt = 0  # GICP: keyframes added to the local map since the target was built
        self._moved = False  # GICP: the local map was rebuilt since the target was built
        self._sweeps: list[_Sweep] = []
        self._stamps = _Stamps()
        self._mapped_at: dict[int, np.ndarray] = {}  # keyframe -> its position when put in the map
        self.loop_closures: list[LoopClosure] = []
        # propagation state
        self._nav: NavState | None = None
        self._pim: gtsam.PreintegratedCombinedMeasurements | None = None
        self._pim_end_ns = 0
        self._imu = ImuBridge(slam.imu_max_gap_s)
        self._T_prev = np.eye(4)  # estimate at the previous sweep
        self._T_prev_imu = np.eye(4)  # IMU prediction at the previous sweep
        self._v_prev = np.zeros(3)
        self._delta_prev = np.eye(4)  # previous sweep-to-sweep motion (constant-velocity model)
        self._period_s = 0.1
        self._timing: str | None = None  # how untimed sweeps are timed, decided at the first one

    # -- the loop ----------------------------------------------------------------------

    def process(self, frame: Frame) -> SweepResult:
        """Estimate the lidar pose at ``frame.sweep``'s start: estimate, solve, commit."""
        estimate = self.estimate(frame)
        if estimate.solve:
            t0 = _timer()
            self.graph.update()
            estimate.timing_ms["graph"] += _timer() - t0
        return self.commit(estimate)

    def estimate(self, frame: Frame, movers: np.ndarray | None = None) -> SweepEstimate:
        """Predict, deskew and register one sweep; queue a graph state if it is a keyframe
        (:meth:`predict`, then :meth:`register`)."""
        return self.register(self.predict(frame, movers))

    def predict(self, frame: Frame, movers: np.ndarray | None = None) -> SweepPrediction:
        """The sweep's predicted pose and its motion: what deskews it, before registration.

        ``movers`` (M, 7) are boxes in ``map`` (x y z yaw l w h, m and rad) where tracked moving
        objects are predicted at this sweep: their points, grown by ``slam.mover_margin_m``,
        are left out of the registration and of the local map (a person walking beside the
        robot is not a surface to align to), while the sweep itself keeps them. Follow it with
        :meth:`register` before the next sweep's prediction.
        """
        sweep = frame.sweep
        if self._sweeps and sweep.stamp_ns <= self._sweeps[-1].stamp_ns:
            raise OdometryError(f"sweep at {sweep.stamp_ns} ns is not after the previous one")
        t0 = _timer()
        prep = frame.prepared if isinstance(frame, PreparedFrame) else None
        if prep is None or not prep.fits(sweep):  # not prepared ahead (or changed since): here
            prep = self._prepare(sweep)
        xyz_all, times_all = prep.xyz, prep.times_s
        imu = self._imu.window(frame.imu, sweep.stamp_ns) if self.use_imu else ImuSamples.empty()
        deskew = self._deskews and len(imu) > 0  # never from a constant-velocity guess (see __init__)
        if self._nav is None:
            self._initialize(sweep.stamp_ns, imu)
            T_pred = self._nav.T_map_imu @ self.T_imu_lidar
            v_pred, T_imu = self._nav.velocity, T_pred
        else:
            self._period_s = (sweep.stamp_ns - self._sweeps[-1].stamp_ns) / NS_PER_S
            T_pred, v_pred, T_imu = self._predict(sweep.stamp_ns, imu)
        xyz_reg, times_reg = xyz_all, times_all  # what registration and the local map see
        keep = prep.source_keep  # one per source voxel, before deskewing: own times
        if movers is not None and len(movers) and len(xyz_all):
            boxes = transform_boxes(movers, np.linalg.inv(T_pred))  # lidar frame, predicted pose
            static = ~points_in_any_box(xyz_all, boxes, self.slam.mover_margin_m)
            xyz_reg, times_reg = xyz_all[static], times_all[static]
            keep = one_per_voxel(xyz_reg, self.source_settings.voxel_m)
        xyz, times = xyz_reg[keep], times_reg[keep]
        cap = self.slam.source_max_points
        if cap and len(xyz) > cap:  # an even subset in bag order: spread over the whole sweep
            even = np.linspace(0, len(xyz) - 1, cap).round().astype(np.int64)
            xyz, times = xyz[even], times[even]

        # deskew: all points to the lidar frame at the sweep start
        motion = self._motion(sweep, imu, T_pred, v_pred, times)
        source = motion.apply(xyz, times) if len(xyz) and deskew else xyz
        return SweepPrediction(
            sweep, prep, len(imu) > 0, deskew, T_pred, v_pred, T_imu, xyz_reg, times_reg, motion, source,
            {"deskew": _timer() - t0},
        )  # fmt: skip

    def register(self, p: SweepPrediction) -> SweepEstimate:
        """Register a predicted sweep to the local map; queue a graph state if it is a keyframe."""
        t1 = _timer()
        # the gyro vetoes registrations only while it is trustworthy: not across a held gap, and
        # not after a run of failures (then the IMU state itself has drifted since the keyframe)
        held_gap = self._imu.last_gap_s > self.slam.imu_max_gap_s
        imu_trusted = p.imu_live and not held_gap and self.verifier.failing < 3
        outcome = self._register(p.source, p.T_pred, imu_known=self.use_imu and imu_trusted)
        reg = outcome.registration if outcome is not None else None
        T = reg.T_target_source if reg is not None else p.T_pred
        if reg is not None:
            self.threshold.update(p.T_pred, T)
        t2 = _timer()

        keyframe = self._is_keyframe(p.sweep.stamp_ns, T, reg, len(p.source))
        cloud = self._keyframe_cloud(p.xyz_reg, p.times_reg, p.motion, p.deskewed) if keyframe else None
        solve = keyframe and len(self._keyframes) > 0  # the first keyframe is the prior's X(0)
        if solve:
            self._queue_state(T, p.v_pred, reg, imu_live=p.imu_live)
        t3 = _timer()
        return SweepEstimate(
            p.sweep, p.prepared.valid, p.prepared.times_s, p.motion, p.deskewed, T, p.T_imu, p.v_pred,
            reg, outcome, keyframe, solve, len(p.source), cloud,
            {"deskew": p.timing_ms["deskew"], "registration": t2 - t1, "graph": t3 - t2, "map": 0.0},
        )  # fmt: skip

    def commit(self, estimate: SweepEstimate) -> SweepResult:
        """After the solve: the optimised keyframe pose, loop closure, local-map update."""
        e = estimate
        T, v = e.T_map_lidar, e.velocity
        t2 = _timer()
        t3 = t4 = t2
        if e.keyframe:
            T, v = self._add_keyframe(e)
            t3 = _timer()
            self._update_map()
            t4 = _timer()
        self._remember(e.sweep.stamp_ns, T, e.T_imu if not e.keyframe else T, v, e.motion)
        timing = dict(e.timing_ms)
        timing["graph"] += t3 - t2
        timing["map"] = t4 - t3
        verified = e.outcome.verified if e.outcome is not None else None
        return SweepResult(
            index=len(self._sweeps) - 1,
            stamp_ns=e.sweep.stamp_ns,
            T_map_lidar=T.copy(),
            keyframe=e.keyframe,
            registered=e.registration is not None,
            num_points=int(e.valid.sum()),
            num_source=e.num_source,
            inlier_fraction=e.registration.inlier_fraction if e.registration is not None else 0.0,
            timing_ms=timing,
            aligned_fraction=verified.aligned_fraction if verified is not None else 0.0,
            recovered=e.outcome is not None and e.outcome.recovered,
            degenerate=verified is not None and e.registration is not None and verified.degenerate,
        )

    # -- steps -------------------------------------------------------------------------

    def prepare(self, frame: Frame) -> PreparedFrame:
        """``frame`` with the part of its work that needs the sweep alone done (usable points,
        their times, the registered subset: :mod:`rugslam.slam.preparation`). Safe to call
        from another thread (it reads the config only), e.g. the one that decodes the bag
        ahead, so that :meth:`estimate` starts from it."""
        s = self.slam
        prepared = prepare_sweep(frame.sweep, s.min_range_m, s.max_range_m, self.source_settings.voxel_m)
        return PreparedFrame(frame.sweep, frame.imu, frame.image, prepared)

    def prepared(self, frames: Iterator[Frame]) -> Iterator[PreparedFrame]:
        """``frames``, each through :meth:`prepare` as it is drawn; closing this closes ``frames``
        (an open bag's reader)."""
        with closing(frames):
            for frame in frames:
                yield self.prepare(frame)

    def _prepare(self, sweep: Sweep) -> PreparedSweep:
        """The preparation in this thread; a sweep without a time field is timed here (column
        angle, with a warning, or not at all: see :meth:`_untimed`)."""
        s = self.slam
        prepared = prepare_sweep(sweep, s.min_range_m, s.max_range_m, self.source_settings.voxel_m)
        if prepared is not None:
            return prepared
        valid, _ = valid_points(sweep, s.min_range_m, s.max_range_m)
        xyz = np.asarray(sweep.xyz, dtype=np.float64)[valid]
        times = self._untimed(sweep, valid)
        return PreparedSweep(
            sweep, sweep.xyz, sweep.time, valid, xyz, times, one_per_voxel(xyz, self.source_settings.voxel_m)
        )

    def _untimed(self, sweep: Sweep, ok: np.ndarray) -> np.ndarray:
        """Times (s) of a sweep's ``ok`` points when it has no time field: the column angle for
        a spinning lidar, else zeros (the sweep is then not deskewed: pretending would distort it)."""
        xyz = np.asarray(sweep.xyz, dtype=np.float64)[ok]
        if self._timing is None:
            mode = self.slam.point_timing
            if mode == "auto":
                mode = "column" if looks_spinning(sweep) else "none"
            self._timing = mode
            if mode == "column":
                log.warning("sweeps have no per-point time field: timing points by their column angle")
            else:
                log.warning(
                    "sweeps have no per-point time field and %s: they are not deskewed",
                    "slam.point_timing is none" if self.slam.point_timing == "none"
                    else "do not look like a spinning lidar's (no ring field, no discrete beams)",
                )  # fmt: skip
        if self._timing == "column" and len(xyz):
            return column_times(xyz, self._period_s)
        return np.zeros(len(xyz))

    def _initialize(self, stamp_ns: int, imu: ImuSamples) -> None:
        """First state: at the origin, gravity-aligned from the first IMU samples (yaw 0)."""
        R_map_lidar = np.eye(3)
        if self.use_imu and len(imu):
            R_map_imu = imu_factors.gravity_aligned_rotation(imu.linear_acceleration)
            R_map_lidar = R_map_imu @ self.T_imu_lidar[:3, :3]
        T0 = np.eye(4)
        T0[:3, :3] = R_map_lidar
        self._nav = self.graph.start(T0)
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

    def _register(self, source: np.ndarray, T_pred: np.ndarray, imu_known: bool) -> Outcome | None:
        """Registration of the deskewed sweep to the local map, verified (and recovered from
        other starting guesses when judged bad); None when there is nothing to register."""
        if self._target is None or len(source) < MIN_POINTS:
            return None
        try:
            prepared = Target(source, self.source_settings, downsample=False)  # already one per voxel
        except RegistrationError as exc:
            log.warning("registration failed (%s): keeping the prediction", exc)
            return None
        # with an IMU, the predicted sweep-to-sweep rotation is the gyro's: registrations must agree
        R_imu = (np.linalg.inv(self._T_prev) @ T_pred)[:3, :3] if imu_known else None
        outcome = self.verifier.run(
            prepared, source, self._target, T_pred, self._T_prev, self.threshold.value_m, R_imu
        )
        finding = self.imu_agreement.observe(outcome.verified, outcome.ok)
        if finding is not None:
            log.warning(finding)
        if not outcome.ok:
            best = outcome.verified
            aligned = f"{best.aligned_fraction:.2f}" if best is not None else "none"
            log.warning(
                "registration failed after %d attempts (aligned %s): keeping the prediction",
                outcome.attempts, aligned,
            )  # fmt: skip
        return outcome

    def _queue_state(self, T: np.ndarray, v: np.ndarray, reg: Registration | None, imu_live: bool) -> None:
        """The keyframe's state and factors, queued in the graph for the next solve."""
        last = self._keyframes.last
        T_i_j = np.linalg.inv(last.T_map_lidar) @ T
        lidar = None
        if reg is not None:
            lidar = (T_i_j, reg.information)
        elif not (self.use_imu and imu_live):  # nothing else ties this state: a loose guess
            lidar = (T_i_j, LOOSE_TIE_INFORMATION)
        pim = self._pim if self.use_imu and imu_live else None
        self.graph.add_keyframe(last.index, T, v, self._nav.bias, lidar, pim)

    def _add_keyframe(self, e: SweepEstimate) -> tuple[np.ndarray, np.ndarray]:
        """The solved keyframe joins the keyframes; returns its optimised pose and velocity."""
        j = len(self._keyframes)
        self._keyframes.append(Keyframe(j, e.sweep.stamp_ns, e.T_map_lidar, e.cloud))
        if not e.solve:  # the first keyframe is the prior's state X(0)
            return e.T_map_lidar, e.velocity
        loop = self.loops.detect(self._keyframes, j)
        if loop is not None:
            log.info("loop closure: keyframe %d to %d (inliers %.2f)", j, loop.i, loop.inlier_fraction)
            self.graph.add_lidar(loop.i, j, loop.T_i_j, loop.information, self.slam.loop_huber_k)
            self.graph.update(extra_iterations=2)
            self.loop_closures.append(loop)
        moved, poses = self.graph.moved_poses()  # only what the solve moved, read at once
        for i, T_i in zip(moved.tolist(), poses, strict=True):
            self._keyframes[i].T_map_lidar = T_i
        T_opt = self._keyframes.last.T_map_lidar
        self._nav = self.graph.nav(j, self._nav.bias)
        self._reset_preintegration(e.sweep.stamp_ns)
        if self._map_moved_m() > self.slam.map_rebuild_m:
            self._rebuild_local_map()
        return T_opt, self._nav.velocity if self.use_imu else e.velocity

    def _keyframe_cloud(
        self, xyz: np.ndarray, times: np.ndarray, motion: SweepMotion, deskew: bool
    ) -> np.ndarray:
        """A keyframe's deskewed sweep at the local map's resolution (registration targets),
        float32 in its lidar frame. It is drawn from the sweep thinned to the export resolution
        first (one point per ``map_export_voxel_m`` voxel, then per registration voxel), as the
        keyframes always were: which point stands for a voxel, and so every pose, stays as it
        was; the export-resolution cloud itself is not kept (nothing read it, and over a long
        run it was most of the keyframes' memory)."""
        keep = one_per_voxel(xyz, self.slam.map_export_voxel_m)
        xyz, times = xyz[keep], times[keep]
        if len(xyz) and deskew:
            xyz = motion.apply(xyz, times)
        return xyz[one_per_voxel(xyz, self.settings.voxel_m)].astype(np.float32)

    def _map_moved_m(self) -> float:
        """m, how far the optimisation moved the keyframes from where the local map has them."""
        if not self._mapped_at:
            return 0.0
        indices = list(self._mapped_at)
        now = np.array([self._keyframes[i].position for i in indices])
        return float(np.max(np.linalg.norm(now - np.array(list(self._mapped_at.values())), axis=1)))

    def _update_map(self) -> None:
        """Add the newest keyframe to the local map: inserted into the voxel map (VGICP), or
        the GICP target rebuilt from the local map."""
        kf = self._keyframes.last
        self._mapped_at[kf.index] = kf.position.copy()
        if self._voxels is not None:
            self._voxels.insert(self._map_cloud(kf), kf.T_map_lidar, key=kf.index)
            self._target = self._voxels if len(self._voxels) >= MIN_POINTS else None
            return
        self._local.add(kf.points_in_map(), kf.position)
        self._unbuilt += 1
        # the rebuild (covariances and a k-d tree over the whole local map) may wait for a few
        # keyframes (slam.target_rebuild_keyframes): the map within map_radius_m changes by one
        # keyframe's edge at a time; never after the local map itself was rebuilt (moved)
        if self._target is None or self._unbuilt >= self.slam.target_rebuild_keyframes or self._moved:
            enough = len(self._local) >= MIN_POINTS
            self._target = Target(self._local.points, self.settings) if enough else None
            self._unbuilt, self._moved = 0, False

    def _map_cloud(self, kf: Keyframe) -> np.ndarray:
        """A keyframe's registration points within ``map_radius_m`` of it (lidar frame): the
        local map holds what lies within that radius, as LIO-SAM's surrounding keyframes do."""
        return within_range(kf.points, self.slam.map_radius_m)

    def _rebuild_local_map(self) -> None:
        """The local map again from the keyframes' current poses, after the graph moved them
        (a loop closure, or the IMU refining the gravity direction): a map left where the old
        estimates put it would drag the next registrations after it, e.g. tilted."""
        position = self._keyframes.last.position
        newest = self._keyframes.last.index  # _update_map adds it next
        near = [i for i in sorted(self._keyframes.within(position, self.slam.map_radius_m)) if i != newest]
        if self._voxels is None:
            # GICP, slam.map_rebuild_cell_m > 0: a place driven through again and again is not
            # rebuilt from every pass, only from the newest few keyframes of each cell (its
            # latest views), so the rebuild costs what the area around the robot holds, not the
            # run's length (a single pass rarely puts more than that in a cell: the same map)
            s = self.slam
            near = self._keyframes.newest_per_cell(near, s.map_rebuild_cell_m, s.map_rebuild_per_cell)
        self._mapped_at = {i: self._keyframes[i].position.copy() for i in near}
        if self._voxels is not None:  # the last horizon's keyframes near the robot, oldest first
            self._voxels = self._voxel_target()
            for i in near[-self._horizon :]:
                kf = self._keyframes[i]
                self._voxels.insert(self._map_cloud(kf), kf.T_map_lidar, refresh=False, key=kf.index)
            return  # _update_map inserts the newest keyframe and refreshes the tree
        self._local = LocalMap(self.slam.map_voxel_m, self.slam.map_points_per_voxel, self.slam.map_radius_m)
        self._local.add(self._keyframes.submap(near), position)  # oldest first: they win full voxels
        self._moved = True

    def _voxel_target(self) -> VoxelTarget:
        return VoxelTarget(self.settings, self._horizon, self.slam.vgicp_context_keyframes, self._clouds)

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
        self._stamps.append(stamp_ns)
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
        return Trajectory(self._stamps.array().copy(), np.stack([self._pose_of(s) for s in self._sweeps]))

    def keyframes(self) -> Trajectory:
        """T_map_lidar of every keyframe (optimised)."""
        return Trajectory(
            np.array([k.stamp_ns for k in self._keyframes], np.int64),
            np.array([k.T_map_lidar for k in self._keyframes]).reshape(-1, 4, 4),
        )

    @property
    def local_map_size(self) -> int:
        """What the registration target is built from: the local map's points (GICP) or the
        voxel map's voxels (VGICP); bounded by the area within ``slam.map_radius_m``."""
        return len(self._voxels) if self._voxels is not None else len(self._local)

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
        stamps = self._stamps.array()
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
        return interpolate_pose(T_a, self._pose_of(nxt), alpha)


class _Stamps:
    """A growing int64 array (sweep stamps): appends are amortised O(1), reads do not copy."""

    def __init__(self) -> None:
        self._data = np.zeros(1024, np.int64)
        self._size = 0

    def append(self, value: int) -> None:
        if self._size == len(self._data):
            self._data = np.concatenate([self._data, np.zeros_like(self._data)])
        self._data[self._size] = value
        self._size += 1

    def array(self) -> np.ndarray:
        return self._data[: self._size]


def _motion_pose(motion: SweepMotion, t_s: float) -> np.ndarray:
    """T_start_t of a sweep motion at ``t_s`` (held outside its span)."""
    times = motion.times_s
    t = float(np.clip(t_s, times[0], times[-1]))
    k = min(int(np.searchsorted(times, t, side="right")) - 1, len(times) - 2)
    alpha = (t - times[k]) / (times[k + 1] - times[k])
    return interpolate_pose(motion.T_start_t[k], motion.T_start_t[k + 1], alpha)
