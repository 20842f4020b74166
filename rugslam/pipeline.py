"""The pipeline: one :meth:`Pipeline.step` per sweep, in the order of the paper's Figure 2.

``step(frame)`` runs the odometry front end (predict, deskew, register, keyframe?), lets the
object stages add their factors to the shared graph, solves it, and commits the odometry
(optimised pose, loop closure, local map); it returns a :class:`FrameResult` with the pose, the
sweep's motion and validity mask (its deskewed points on demand) and the slots the object and
mapping stages fill. ``results()`` gives the :class:`~rugslam.results.Results` of the run.

``run_map`` is what `rugslam map` runs: check the output folder, open the bag, plan, loop
``step``, write (:mod:`rugslam.outputs`). Ctrl-C (or SIGTERM) stops the loop after the sweep
in progress (a second one at once): what was processed is still written, as one set, and the
returned :class:`MapRun` says it was interrupted.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rugslam.config import Config
from rugslam.errors import BagError, RugslamError
from rugslam.geometry import transform_boxes, transform_points
from rugslam.interrupt import StopRequest, graceful_interrupt
from rugslam.io.bag_reader import BagReader, open_bag
from rugslam.io.frames import SensorTopics, SensorUnits, find_topics, iter_frames
from rugslam.io.output_set import check_output_dir
from rugslam.io.plausibility import InputReport, check_inputs
from rugslam.io.prefetch import prefetch
from rugslam.mapping.process import MapperProcess
from rugslam.mapping.removal import StaticMapper
from rugslam.mapping.worker import MapperThread
from rugslam.objects.detection.camera import CameraStage, ImageDetector, camera_stage, make_image_detector
from rugslam.objects.detection.context import ContextDetector
from rugslam.objects.detection.lidar import LidarDetector, detections_of
from rugslam.objects.detection.worker import ClusterWorker
from rugslam.objects.landmarks import ObjectLandmarks
from rugslam.objects.prediction.track_futures import TrackFutures
from rugslam.objects.tracking.fusion import FusionTracker
from rugslam.results import Results
from rugslam.slam.deskew import SweepMotion
from rugslam.slam.graph import LioGraph
from rugslam.slam.odometry import Odometry, SweepEstimate, SweepResult
from rugslam.slam.trajectory_check import implausible_motion
from rugslam.threads import single_threaded_blas, spare_core
from rugslam.types import (
    NS_PER_S,
    OTHER_CLASS_ID,
    Detection,
    Frame,
    FrameDetections,
    Futures,
    Sweep,
    TrackedObject,
    TrackReport,
)

if TYPE_CHECKING:
    from rugslam.outputs import RunWriter

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MapPlan:
    """What a run will read: the pre-check printed before it starts."""

    bag: Path
    topics: SensorTopics
    lidar_frame: str | None
    imu_frame: str | None
    T_imu_lidar: np.ndarray | None
    lidar_only: bool
    inputs: InputReport | None = None
    camera_detector: str = "none"  # camera.detector: whether the camera's images are read at all

    def format(self) -> str:
        lines = [f"bag     {self.bag}", f"lidar   {self.topics.lidar}"]
        lines.append(f"imu     {self.topics.imu or '(none: lidar-only odometry)'}")
        camera = self.topics.camera or "(none)"
        if self.topics.camera and self.camera_detector == "none":
            camera += " (not read: camera.detector is none)"
        elif self.topics.camera:
            camera += f" (camera.detector {self.camera_detector})"
        lines.append(f"camera  {camera}")
        if self.T_imu_lidar is not None:
            t = self.T_imu_lidar[:3, 3]
            where = f"t = [{t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}] m"
            lines.append(f"extrinsic {self.imu_frame} <- {self.lidar_frame}: {where}")
        return "\n".join(lines)


@dataclass
class FrameResult:
    """What the pipeline made of one sweep.

    ``odometry`` is the light per-sweep record the run keeps; the rest lives only as long as the
    caller holds it. The slots ``detections`` .. ``labels`` are filled by the object and mapping
    stages where they run (None where they did not).
    """

    odometry: SweepResult
    estimate: SweepEstimate = field(repr=False)
    detections: FrameDetections | None = None  # lidar boxes in the lidar frame, image boxes
    tracks: TrackReport | None = None  # confirmed tracks in map
    # confirmed tracks in map that tracks.csv leaves out for their mean detector score alone
    # (report_min_score): the map still cleans their points (mapping.clean_unreported_tracks)
    held_back: TrackReport | None = None
    futures: Futures | None = None  # their predicted positions
    # (K, 7) m, rad in map: the detection boxes down to mapping.detection_min_score, for the mapper
    map_boxes: np.ndarray | None = None
    # the sweeps whose per-point labels were decided at this step (mapping.delay_sweeps behind):
    # (index, (N_i,) uint32: 9 static, 251 moving, 0 unused)
    labels: list[tuple[int, np.ndarray]] = field(default_factory=list)

    @property
    def index(self) -> int:
        return self.odometry.index

    @property
    def stamp_ns(self) -> int:
        return self.odometry.stamp_ns

    @property
    def T_map_lidar(self) -> np.ndarray:
        """(4, 4) the pose at the sweep start, as estimated at this sweep."""
        return self.odometry.T_map_lidar

    @property
    def sweep(self) -> Sweep:
        """The input sweep, as read from the bag."""
        return self.estimate.sweep

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: the input points the odometry used (finite, in range, timed)."""
        return self.estimate.valid

    @property
    def motion(self) -> SweepMotion:
        """The lidar's motion over the sweep, in its start frame."""
        return self.estimate.motion

    def points(self) -> np.ndarray:
        """(V, 3) the valid points deskewed to the lidar frame at the sweep start, full resolution."""
        return self.estimate.points()

    @property
    def timing_ms(self) -> dict[str, float]:
        return self.odometry.timing_ms


@dataclass
class _Registered:
    """A sweep between the odometry's commit and the object stages (:meth:`Pipeline.stream`)."""

    frame: Frame
    result: FrameResult
    token: int  # its name for the detection worker


class Pipeline:
    """The stages of a run over one shared factor graph.

    ``T_imu_lidar`` is the lidar's pose in the IMU frame; ``use_imu=False`` runs lidar-only.
    ``camera`` (built by :meth:`from_bag` from the bag's camera and ``cfg.camera``) detects
    objects in each sweep's image and gives the fusion tracker its projector; None (or a stage
    that found the camera unusable) tracks from the lidar alone. Build one for a bag with
    :meth:`from_bag`.
    """

    def __init__(
        self,
        cfg: Config,
        T_imu_lidar: np.ndarray | None = None,
        use_imu: bool = True,
        plan: MapPlan | None = None,
        objects: bool = True,
        camera: CameraStage | None = None,
    ):
        self.cfg = cfg
        self.plan = plan
        T = np.eye(4) if T_imu_lidar is None else np.asarray(T_imu_lidar, dtype=np.float64)
        self.graph = LioGraph(cfg.slam, T, use_imu)
        self.odometry = Odometry(cfg.slam, T, use_imu, graph=self.graph)
        # the object stages: detection in the lidar frame, tracking in map with the estimated pose
        self.detector = LidarDetector(cfg.detection) if objects else None
        # each sweep is clustered while it registers, in a process of its own (detection.process);
        # forked here, before this pipeline's threads start (no lock of theirs is copied held);
        # on one core a second process would only add the hand-over
        processes = spare_core()
        self.clusters = ClusterWorker(self.detector, cfg.detection.process and processes) if objects else None
        self.mapper = StaticMapper(cfg.mapping, voxel_m=cfg.slam.map_export_voxel_m)
        # the mapper decides each sweep delay_sweeps late and nothing upstream reads it: it can
        # work beside the next sweeps' registration and tracking, in a process of its own
        # (mapping.process: no GIL shared with the main thread) or in a thread
        self.mapping: MapperProcess | MapperThread | None = None
        if cfg.mapping.process and processes:
            self.mapping = MapperProcess(self.mapper)
            self.mapper = self.mapping  # its reads (maps, times) go to the process
        elif cfg.mapping.thread:
            self.mapping = MapperThread(self.mapper)
        self._mapper_reported = 0  # the mapper calls whose times a sweep's timing reported
        # the scene's memory (detection.context): past sweeps at their poses say which clusters
        # stood there long before (not actors) and which moved into free space (class "other")
        use_context = objects and cfg.detection.context.enabled
        self.context = ContextDetector(cfg.detection, self.detector) if use_context else None
        # a run reports its coasting tracks too (tracks.csv marks them, state=coasting): their
        # predicted boxes keep cleaning an object the detector lost for a few sweeps (the demo:
        # RR 94.2 -> 94.9 %, DA 98.8 -> 99.4 %); `tracking.report_coasting` is for detection files
        tracking = cfg.tracking.model_copy(update={"report_coasting": True})
        # image boxes and the lidar -> pixel projection (/tf_static, CameraInfo) where the camera is used
        self.camera = camera if objects and camera is not None and camera.enabled else None
        if self.camera is not None:
            tracking = self.camera.tracking_config(tracking)  # the image size from CameraInfo
        projector = self.camera.projector if self.camera is not None else None
        self.tracker = FusionTracker(tracking, project=projector) if objects else None
        landmarks = objects and cfg.tracking.landmarks.enabled
        self.landmarks = ObjectLandmarks(cfg.tracking.landmarks) if landmarks else None
        self.predictor = TrackFutures(cfg.prediction) if objects else None
        self.sweeps: list[SweepResult] = []
        self.tracks: list[TrackReport] = []  # per sweep, the confirmed tracks (when objects run)
        self.futures: list[Futures] = []  # per sweep with tracks, their predicted positions
        self._submitted = 0  # sweeps handed to the odometry (the detection's tokens)

    @staticmethod
    def from_bag(
        bag: BagReader,
        cfg: Config | None = None,
        objects: bool = True,
        image_detector: ImageDetector | None = None,
    ) -> Pipeline:
        """The pipeline for ``bag``: its topics and extrinsic planned (a one-line error where
        the bag cannot be mapped), ``pipeline.plan`` says what was chosen. ``objects=False``
        runs odometry and the map alone (no detection or tracking). With ``camera.detector``
        set, ``image_detector`` (default: made here from ``cfg.camera``) runs on each sweep's
        image; a bag whose camera cannot be used runs lidar-only, with one warning."""
        cfg = cfg or Config()
        plan = plan_run(bag, cfg)
        camera = None
        if objects and cfg.camera.detector != "none":
            detector = image_detector or make_image_detector(cfg.camera)
            camera = camera_stage(bag, plan.topics, cfg.camera, detector, plan.lidar_frame)
        return Pipeline(
            cfg, plan.T_imu_lidar, use_imu=not plan.lidar_only, plan=plan, objects=objects, camera=camera
        )

    def frames(self, bag: BagReader) -> Iterator[Frame]:
        """The bag's frames (sweep + IMU since the last one) for the planned topics, each with
        the odometry's per-sweep preparation done as it is read (in the reading thread when
        prefetched, as ``run_map`` does: :meth:`rugslam.slam.odometry.Odometry.prepare`)."""
        if self.plan is None:
            raise RugslamError("this pipeline was not planned from a bag: build it with Pipeline.from_bag")
        io = self.cfg.io
        offset_ns = int(round(io.imu_time_offset_s * NS_PER_S))
        units = SensorUnits(io.point_time_scale, io.imu_gyro_scale, io.imu_accel_scale, offset_ns)
        t = self.plan.topics
        camera = t.camera if self.camera is not None else None  # images are decoded only where detected
        frames = iter_frames(bag, t.lidar, t.imu, camera, io.max_image_offset_s, io.max_latency_s, units)
        return self.odometry.prepared(frames)

    def step(self, frame: Frame) -> FrameResult:
        """One sweep through every stage."""
        return self._objects_and_map(self._odometry_step(frame))

    def stream(self, frames: Iterable[Frame]) -> Iterator[FrameResult]:
        """Each frame's result, in order, the same as :meth:`step` gives, bit for bit.

        Where the lidar detector clusters in a process of its own (``detection.process``), a
        sweep's object stages and map run after the next sweep has registered: the process
        clusters each sweep during the next one's registration, so the main process does not
        wait for it (timing.csv's ``detection_ms``, which holds that wait, fell from 30.5 to
        13-14 ms a sweep on sim00_20s, with the shared-memory hand-over of
        :class:`~rugslam.objects.detection.worker.ClusterWorker`). ``rugslam map`` runs this.
        The odometry reads nothing from the object stages, except the movers' boxes of
        ``slam.exclude_movers``, which need the previous sweep's tracks first: with it on, each
        sweep runs through every stage before the next.
        """
        if not self._lag:
            for frame in frames:
                yield self.step(frame)
            return
        held: _Registered | None = None  # registered, its object stages not run yet
        source = iter(frames)
        while True:
            try:
                frame = next(source, None)
                registered = None if frame is None else self._odometry_step(frame)
            except BaseException:  # reading or registering failed: the sweep before still comes out
                if held is not None:
                    yield self._objects_and_map(held)
                raise
            if held is not None:
                yield self._objects_and_map(held)
            if registered is None:
                return
            held = registered

    @property
    def _lag(self) -> bool:
        """Whether :meth:`stream` runs a sweep's object stages after the next one's registration."""
        return self.clusters is not None and self.clusters.in_process and not self.cfg.slam.exclude_movers

    def _odometry_step(self, frame: Frame) -> _Registered:
        """A sweep's pose: predicted, handed to the detection (which clusters it meanwhile),
        registered, solved, committed."""
        movers = self._movers(frame.sweep.stamp_ns)  # tracked movers' boxes, predicted to now
        predicted = self.odometry.predict(frame, movers)  # the pose predicted, the sweep's motion
        self._submitted += 1
        if self.clusters is not None:  # deskewed at full resolution and clustered while it registers
            self.clusters.submit(*predicted.deskew_inputs(), token=self._submitted)
        estimate = self.odometry.register(predicted)  # register, keyframe?
        # object stages add their landmark factors to self.graph here, before the solve
        if estimate.solve:
            t0 = time.perf_counter()
            self.graph.update()
            estimate.timing_ms["graph"] += 1e3 * (time.perf_counter() - t0)
        sweep = self.odometry.commit(estimate)  # optimised pose, loop closure, local map
        return _Registered(frame, FrameResult(sweep, estimate), self._submitted)

    def _objects_and_map(self, registered: _Registered) -> FrameResult:
        """A registered sweep's objects (detected, tracked, predicted) and its points through
        the static mapper."""
        frame, result = registered.frame, registered.result
        sweep = result.odometry
        if self.detector is not None:
            t0 = time.perf_counter()
            # one detection pass down to the lower of the two scores: the tracker and the map
            # each take their own share (_hand_over)
            low = self._lowest_score()
            points, clusters = self.clusters.collect(registered.token)  # lidar frame
            result.estimate.use_points(points)
            if self.context is not None:  # the previous sweep's tracks exempt stopped movers
                self.context.update_tracks(self.tracks[-1] if self.tracks else None)
                found = self.context.detections(
                    clusters, result.points(), result.stamp_ns, result.T_map_lidar, low
                )
            else:
                found = detections_of(clusters, result.stamp_ns, low)
            found, low, result.map_boxes = self._hand_over(found, result.T_map_lidar)
            result.detections = FrameDetections.from_detections(result.stamp_ns, found, None, low)
            if self.camera is not None:  # the image within io.max_image_offset_s, or a lidar-only frame
                result.detections = self.camera.attach(result.detections, self.camera.detect(frame.image))
            t1 = time.perf_counter()
            result.tracks = self.tracker.step(result.detections, result.T_map_lidar)  # in map
            result.held_back = self.tracker.held_back
            self.tracks.append(result.tracks)
            t2 = time.perf_counter()
            smoothed = None
            if self.landmarks is not None:  # the tracks' states in the fixed-lag smoother
                measured = transform_points(result.T_map_lidar, result.detections.boxes[:, :3])
                self.landmarks.update(result.tracks, measured)
                smoothed = self.landmarks.history
            t_landmarks = time.perf_counter()
            # MANTRA + KF (or the KF alone) from the histories, smoothed inside the lag
            result.futures = self.predictor.update(result.tracks, smoothed)
            if result.futures is not None:
                self.futures.append(_light(result.futures, result.stamp_ns))
            t3 = time.perf_counter()
            sweep.timing_ms["detection"] = 1e3 * (t1 - t0)  # lidar and, where used, camera
            sweep.timing_ms["clustering_cpu"] = self.clusters.cpu_ms  # in the detection process
            sweep.timing_ms["tracking"] = 1e3 * (t2 - t1)
            sweep.timing_ms["landmarks"] = 1e3 * (t_landmarks - t2)
            sweep.timing_ms["prediction"] = 1e3 * (t3 - t_landmarks)
        t0 = time.perf_counter()
        result.labels = self._clean(result)  # dynamic points out, static map in
        sweep.timing_ms["clean"] = 1e3 * (time.perf_counter() - t0)
        sweep.timing_ms["mapper"], sweep.timing_ms["mapper_cpu"] = self.mapper_times()
        self.sweeps.append(sweep)
        return result

    def _lowest_score(self) -> float:
        """The least person / trolley score detected: the operating one, or the map's or the
        tracker's second pass's where lower."""
        scores = (self.cfg.mapping.detection_min_score, self.cfg.tracking.second_pass_min_score)
        return min([self.detector.min_score, *(s for s in scores if s is not None)])

    def _hand_over(
        self, found: list[Detection], T_map_lidar: np.ndarray
    ) -> tuple[list[Detection], list[Detection], np.ndarray | None]:
        """Split one sweep's detections (lidar frame): the tracker's (person / trolley at or above
        the detector's operating score, and every ``other``), its low-score ones (from
        ``tracking.second_pass_min_score`` up to the operating score; none where that is off),
        and the mapper's boxes in map (every detection at or above
        ``mapping.detection_min_score``; None where that is off)."""
        op = self.detector.min_score
        tracked = [d for d in found if d.class_id == OTHER_CLASS_ID or d.score >= op]
        second = self.cfg.tracking.second_pass_min_score
        low = (
            []
            if second is None
            else [d for d in found if d.class_id != OTHER_CLASS_ID and second <= d.score < op]
        )
        map_score = self.cfg.mapping.detection_min_score
        if map_score is None:
            return tracked, low, None
        rows = [d.box.as_row() for d in found if d.box is not None and d.score >= map_score]
        boxes = transform_boxes(np.array(rows, np.float64).reshape(-1, 7), T_map_lidar)
        return tracked, low, boxes

    def _movers(self, stamp_ns: int) -> np.ndarray | None:
        """(M, 7) boxes in map of the last sweep's tracks moving at least ``slam.mover_min_speed_mps``,
        moved on by their velocity to ``stamp_ns``; None where nothing is tracked or it is off."""
        slam = self.cfg.slam
        if not slam.exclude_movers or not self.tracks or len(self.tracks[-1].ids) == 0:
            return None
        last = self.tracks[-1]
        moving = np.linalg.norm(last.velocities[:, :2], axis=1) >= slam.mover_min_speed_mps
        boxes = last.boxes[moving].copy()
        boxes[:, :3] += last.velocities[moving] * ((stamp_ns - last.stamp_ns) / NS_PER_S)
        return boxes

    def _clean(self, result: FrameResult) -> list[tuple[int, np.ndarray]]:
        """The sweep, deskewed into ``map`` in bag order, through the static mapper (in its
        thread, with ``mapping.thread``); the labels of the sweeps committed meanwhile."""
        tracks = mapper_tracks(result, self.cfg.mapping.clean_unreported_tracks)
        lidar_points = result.points()

        def mapper_args() -> tuple:
            # the valid points only, with their mask (StaticMapper.add_sweep takes them so)
            sweep, valid = result.sweep, result.valid
            points = transform_points(result.T_map_lidar, lidar_points)
            times_ns = sweep.stamp_ns + np.round(result.estimate.times_s * NS_PER_S).astype(np.int64)
            return (result.index, points, times_ns, valid, tracks, result.T_map_lidar, sweep.intensity,
                    result.futures, result.map_boxes)  # fmt: skip

        if self.mapping is not None:
            return self.mapping.submit(mapper_args)
        return self.mapper.add_sweep(*mapper_args())

    def mapper_times(self) -> tuple[float, float]:
        """Wall and CPU ms (the mapper thread's) of the mapper calls that ended since the last
        ask: inline, this sweep's; in the worker thread, those it finished meanwhile (see
        :data:`rugslam.outputs.MAPPER_TIMES`)."""
        m = self.mapper
        n = min(len(m.ms), len(m.cpu_ms))  # the worker appends to both: read what both hold
        done = slice(self._mapper_reported, n)
        self._mapper_reported = n
        return float(sum(m.ms[done])), float(sum(m.cpu_ms[done]))

    def finish(self) -> list[tuple[int, np.ndarray]]:
        """End of the input (or an interrupted run): the labels of every sweep still held (the
        detection process ends here)."""
        if self.clusters is not None:
            self.clusters.close()
        if self.mapping is not None:
            return self.mapping.finish()
        return self.mapper.finish()

    def close(self) -> None:
        """End the pipeline's processes (detection, mapper) once its results are taken
        (idempotent; at exit they end anyway)."""
        if self.clusters is not None:
            self.clusters.close()
        if isinstance(self.mapping, MapperProcess):
            self.mapping.close()

    def results(self) -> Results:
        """The run so far: final trajectory, keyframes, per-sweep records and the maps (call
        :meth:`finish` first for the sweeps the mapper still holds)."""
        if self.mapping is not None:  # the maps are read here: the worker must be idle
            self.mapping.wait()
        return Results(
            trajectory=self.odometry.trajectory(),
            keyframes=self.odometry.keyframes(),
            sweeps=list(self.sweeps),
            loop_closures=len(self.odometry.loop_closures),
            raw_map_points=self.mapper.raw_points(),
            static_map_points=self.mapper.static_points(),
            raw_map_intensity=self.mapper.raw_intensities(),
            static_map_intensity=self.mapper.static_intensities(),
            tracks=list(self.tracks),
            futures=list(self.futures),
            _odometry=self.odometry,
        )


def _light(futures: Futures, stamp_ns: int) -> Futures:
    """What a run keeps of one sweep's futures: the selected ones (float32, the only candidate
    kept is the selection itself, a view), stamped."""
    selected = futures.selected.astype(np.float32)
    return Futures(futures.track_ids, futures.step_ns, selected, selected[:, None], futures.from_kf, stamp_ns)


@dataclass
class MapRun:
    """A finished (or interrupted) run: its results and where they were written."""

    output: Path
    plan: MapPlan
    results: Results | None = None
    wall_s: float = 0.0
    interrupted: bool = False
    warnings: list[str] = field(default_factory=list)  # implausible motion, input findings
    report: Path | None = None  # report.html, once written
    # wall and CPU ms of the mapper after the last sweep's timing row: the sweeps still in its
    # queue and those it held, committed at the end (Pipeline.mapper_times after finish)
    mapper_end_ms: tuple[float, float] = (0.0, 0.0)

    @property
    def sweeps(self) -> list[SweepResult]:
        return self.results.sweeps if self.results else []

    @property
    def length_m(self) -> float:
        traj = self.trajectory
        if traj is None or len(traj) < 2:
            return 0.0
        return float(np.sum(np.linalg.norm(np.diff(traj.poses[:, :3, 3], axis=0), axis=1)))

    def summary(self) -> dict:
        """The run in numbers (summary.json): counts, per-stage ms, what was suspicious."""
        from rugslam import __version__
        from rugslam.outputs import BESIDE_TIMES, STAGES

        stage_ms = {}
        for stage in (*STAGES, *BESIDE_TIMES):
            values = np.array([s.timing_ms.get(stage, 0.0) for s in self.sweeps])
            if len(values):
                stage_ms[stage] = {"mean": float(values.mean()), "max": float(values.max())}
        end_wall, end_cpu = self.mapper_end_ms
        return {
            "rugslam_version": __version__,
            "bag": str(self.plan.bag),
            "sweeps": len(self.sweeps),
            "interrupted": self.interrupted,
            "wall_s": round(self.wall_s, 3),
            "sweeps_per_s": round(self.sweeps_per_s, 3),
            "trajectory_length_m": round(self.length_m, 3),
            "keyframes": self.keyframes,
            "loop_closures": self.loop_closures,
            "failed_registrations": self.failed_registrations,
            "recovered_registrations": self.recovered_registrations,
            "degenerate_registrations": self.degenerate_registrations,
            "lidar_only": self.plan.lidar_only,
            "raw_map_points": self.map_points,
            "static_map_points": self.static_points,
            "stage_ms": stage_ms,
            "mapper_end_ms": {"wall": round(end_wall, 2), "cpu": round(end_cpu, 2)},
            "warnings": list(self.warnings),
        }

    @property
    def trajectory(self):
        return self.results.trajectory if self.results else None

    @property
    def keyframes(self) -> int:
        return len(self.results.keyframes) if self.results else 0

    @property
    def loop_closures(self) -> int:
        return self.results.loop_closures if self.results else 0

    @property
    def map_points(self) -> int:
        return len(self.results.raw_map()) if self.results else 0

    @property
    def static_points(self) -> int:
        return len(self.results.static_map()) if self.results else 0

    @property
    def failed_registrations(self) -> int:
        return self.results.failed_registrations if self.results else 0

    @property
    def recovered_registrations(self) -> int:
        return self.results.recovered_registrations if self.results else 0

    @property
    def degenerate_registrations(self) -> int:
        return self.results.degenerate_registrations if self.results else 0

    @property
    def sweeps_per_s(self) -> float:
        return len(self.sweeps) / self.wall_s if self.wall_s > 0 else 0.0

    def format(self) -> str:
        state = "interrupted after" if self.interrupted else "mapped"
        length = self.length_m
        from rugslam.outputs import RUN_FILES

        return "\n".join(
            [
                f"{state} {len(self.sweeps)} sweeps in {self.wall_s:.1f} s "
                f"({self.sweeps_per_s:.1f} sweeps/s)",
                f"  trajectory {length:.1f} m, {self.keyframes} keyframes, "
                f"{self.loop_closures} loop closures, {self.failed_registrations} failed registrations "
                f"({self.recovered_registrations} recovered, {self.degenerate_registrations} degenerate)",
                f"  map {self.static_points} points clean, {self.map_points} raw",
                f"  outputs in {self.output}: {' '.join(RUN_FILES)}",
                *([f"  report  {self.report}"] if self.report else []),
                *(f"  warning: {w}" for w in self.warnings),
            ]
        )


def plan_run(bag: BagReader, cfg: Config) -> MapPlan:
    """Choose topics and the IMU-lidar extrinsic; raise a one-line error where impossible."""
    topics = find_topics(
        bag, cfg.io.lidar_topic, cfg.io.imu_topic, cfg.io.camera_topic, cfg.io.camera_info_topic
    )
    if topics.lidar is None:
        raise BagError(f"{bag.path}: no lidar topic (sensor_msgs/PointCloud2) in the bag")
    if bag.topics(stamps=False)[topics.lidar].count == 0:
        raise BagError(f"{bag.path}: lidar topic {topics.lidar!r} has no messages")
    if topics.imu is None and cfg.slam.require_imu:
        raise BagError(f"{bag.path}: no IMU topic (sensor_msgs/Imu), and slam.require_imu is set")
    if topics.imu is None:
        log.warning("%s: no IMU topic: running lidar-only odometry", bag.path)
    inputs = check_inputs(bag, topics.lidar, topics.imu, cfg.io)
    lidar_frame = _first_frame_id(bag, topics.lidar)
    imu_frame = _first_frame_id(bag, topics.imu) if topics.imu else None
    T_imu_lidar = None
    if imu_frame is not None and lidar_frame != imu_frame:
        try:
            T_imu_lidar = bag.transform_tree().lookup(imu_frame, lidar_frame)
        except BagError:
            log.warning("no /tf_static transform %s -> %s: assuming identity", imu_frame, lidar_frame)
    return MapPlan(
        bag.path, topics, lidar_frame, imu_frame, T_imu_lidar, topics.imu is None, inputs, cfg.camera.detector
    )


def _first_frame_id(bag: BagReader, topic: str) -> str | None:
    for _, _, msg in bag.messages([topic]):
        return msg.header.frame_id.lstrip("/")
    return None


def mapper_tracks(result: FrameResult, clean_unreported: bool) -> list[TrackedObject]:
    """The tracked objects whose points the map removes in this sweep: the reported tracks, and
    with ``clean_unreported`` (``mapping.clean_unreported_tracks``) those held back for their mean
    score."""
    tracks = result.tracks.records() if result.tracks is not None else []
    if clean_unreported and result.held_back is not None:
        tracks += result.held_back.records()
    return tracks


def run_map(
    bag_path: str | Path,
    output: str | Path,
    cfg: Config | None = None,
    *,
    max_frames: int | None = None,
    progress: bool = False,
    on_plan: Callable[[MapPlan], None] | None = None,
    frames: Callable[[Iterable[Frame]], Iterator[Frame]] | None = None,
    objects: bool = True,
    on_step: Callable[[FrameResult], None] | None = None,
    report: bool = True,
) -> MapRun:
    """Map ``bag_path`` into ``output``; see :mod:`rugslam.outputs` for the files written.

    ``output`` is checked before any work; the outputs that grow with the run (poses, timing,
    tracks, futures, labels) are streamed into it per sweep, so a kill loses at most the sweep
    in progress, and the manifest written last marks the set complete
    (:class:`~rugslam.outputs.RunWriter`, :class:`~rugslam.io.output_set.LiveSet`).
    ``on_plan`` is called with the pre-check before the loop starts; ``frames`` may wrap the
    frame iterator (tests use it to interrupt a run); ``on_step`` sees every sweep's
    :class:`FrameResult` (benchmarks keep the detections from it). ``report`` writes
    report.html after a run that was not interrupted, with every score against the ground truth
    when the bag lies in a `rugslam sim` folder (a report that fails is a warning: the run's files
    are already whole).
    """
    cfg = cfg or Config()
    out = check_output_dir(output)
    # a missing or corrupt camera model is one line before the bag is opened
    image_detector = make_image_detector(cfg.camera) if objects else None
    with open_bag(bag_path) as bag:
        pipeline = Pipeline.from_bag(bag, cfg, objects=objects, image_detector=image_detector)
        with closing(pipeline):  # its processes end with the run
            run = _map_bag(pipeline, bag, bag_path, out, cfg, max_frames, progress, frames, on_step, on_plan)
    if report and not run.interrupted:
        _write_report(run, _simulation_of(bag_path))
    return run


def _map_bag(
    pipeline: Pipeline,
    bag: BagReader,
    bag_path: str | Path,
    out: Path,
    cfg: Config,
    max_frames: int | None,
    progress: bool,
    frames: Callable[[Iterable[Frame]], Iterator[Frame]] | None,
    on_step: Callable[[FrameResult], None] | None,
    on_plan: Callable[[MapPlan], None] | None,
) -> MapRun:
    """run_map's loop and writing, on a planned pipeline."""
    from rugslam.outputs import RunWriter

    if on_plan is not None:
        on_plan(pipeline.plan)
    run = MapRun(out, pipeline.plan)
    # the next sweeps are decoded in a second thread while this one is processed
    reading = prefetch(pipeline.frames(bag), cfg.io.prefetch_frames)
    source: Iterable[Frame] = reading if frames is None else frames(reading)
    with single_threaded_blas(), closing(reading), RunWriter(out, cfg) as writer:  # streams into OUT
        started = time.perf_counter()
        with graceful_interrupt() as stop:
            try:
                _loop(pipeline, source, max_frames, progress, stop, writer, on_step)
            except KeyboardInterrupt:  # a second Ctrl-C, or one raised while reading the bag
                run.interrupted = True
        run.interrupted = run.interrupted or stop.requested
        run.wall_s = time.perf_counter() - started
        _check_something_mapped(bag_path, pipeline.sweeps)
        # a first Ctrl-C while writing waits for the set to be whole; a second abandons it
        # (the previous set comes back)
        with graceful_interrupt() as stop_writing:
            writer.add_labels(pipeline.finish())
            run.mapper_end_ms = pipeline.mapper_times()
            run.results = pipeline.results()
            run.warnings = _warnings(pipeline, run.results, cfg)
            writer.finish(run.results, run.summary())
        run.interrupted = run.interrupted or stop_writing.requested
    return run


def _simulation_of(bag_path: str | Path) -> Path | None:
    """The `rugslam sim` folder holding ``bag_path`` (SIM/bag beside SIM/ground_truth), if any."""
    sim = Path(bag_path).resolve().parent
    return sim if (sim / "ground_truth" / "lidar_poses_tum.txt").is_file() else None


def _write_report(run: MapRun, sim_dir: Path | None) -> None:
    """report.html beside the run's files, with the scores against the simulator's ground truth
    when the bag is a simulator recording; a failure is said, never raised."""
    from rugslam.report import write_report

    scores = None
    if sim_dir is not None:
        from rugslam.eval.run import evaluate_run

        try:
            scores = evaluate_run(sim_dir, run.output)
        except (RugslamError, OSError, ValueError) as exc:  # the page without scores still helps
            run.warnings.append(f"report.html without scores: {exc}")
    try:
        run.report = write_report(run.output, scores=scores)
    except (RugslamError, OSError, ValueError) as exc:
        run.warnings.append(f"report.html not written: {exc}")
        log.warning("report.html not written: %s", exc)


def _check_something_mapped(bag_path: str | Path, sweeps: list[SweepResult]) -> None:
    if not sweeps:
        raise RugslamError(f"{bag_path}: no sweep was processed, nothing to write")
    if not any(s.num_points for s in sweeps):
        raise RugslamError(
            f"{bag_path}: none of the {len(sweeps)} sweeps has a usable point "
            f"(finite, within slam.min_range_m..max_range_m): nothing to map"
        )


def _warnings(pipeline: Pipeline, results: Results, cfg: Config) -> list[str]:
    """What the end of the run should say: input findings and implausible motion."""
    slam = cfg.slam
    return [
        *(pipeline.plan.inputs.warnings if pipeline.plan and pipeline.plan.inputs else ()),
        *pipeline.odometry.imu_agreement.findings,
        *implausible_motion(results.trajectory, slam.max_speed_mps, slam.max_turn_rate_rad_s),
    ]


def _loop(
    pipeline: Pipeline,
    frames: Iterable[Frame],
    max_frames: int | None,
    progress: bool,
    stop: StopRequest,
    writer: RunWriter,
    on_step: Callable[[FrameResult], None] | None = None,
) -> None:
    """Process frames until the bag ends, ``max_frames`` are done, or Ctrl-C asks to stop
    (checked between frames, so every stage's state is always whole); each sweep's outputs
    are streamed by ``writer`` as it is done."""
    from tqdm import tqdm

    bar = tqdm(total=max_frames, unit="sweep", desc="map", disable=not progress)

    def wanted() -> Iterator[Frame]:
        for count, frame in enumerate(frames):
            if stop.requested or (max_frames is not None and count >= max_frames):
                return
            yield frame

    try:
        for result in pipeline.stream(wanted()):
            writer.add(result)
            if on_step is not None:
                on_step(result)
            bar.update(1)
    finally:
        bar.close()
