"""The `rugslam map` pipeline: bag -> frames -> odometry -> trajectory, map and timing files.

``run_map`` reads the bag once, frame by frame, feeds the :class:`~rugslam.slam.odometry.Odometry`
loop and writes, atomically, into the output folder:

- ``poses_tum.txt`` / ``poses_kitti.txt``: T_map_lidar at each sweep start (one line per sweep);
- ``map.pcd``: every keyframe's deskewed points in the map, voxel-downsampled;
- ``config.yaml``: the effective configuration;
- ``timing.csv``: per sweep, the milliseconds of each stage and whether registration succeeded.

Ctrl-C stops the loop after the sweep in progress (a second one at once): what was processed
is still written and the returned :class:`MapRun` says it was interrupted.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rugslam.config import Config, write_config
from rugslam.errors import BagError, RugslamError
from rugslam.interrupt import StopRequest, graceful_interrupt
from rugslam.io.bag_reader import BagReader, open_bag
from rugslam.io.files import atomic_write_text
from rugslam.io.frames import SensorTopics, find_topics, iter_frames
from rugslam.io.poses import write_kitti, write_tum
from rugslam.mapping.export import write_pcd
from rugslam.mapping.voxel_map import VoxelMap
from rugslam.slam.keyframes import transform_points
from rugslam.slam.odometry import Odometry, SweepResult
from rugslam.types import Frame, Trajectory

log = logging.getLogger(__name__)

TIMING_COLUMNS = (
    "index",
    "stamp_ns",
    "points",
    "source_points",
    "keyframe",
    "registered",
    "inlier_fraction",
    "deskew_ms",
    "registration_ms",
    "graph_ms",
    "map_ms",
    "total_ms",
)


@dataclass(frozen=True)
class MapPlan:
    """What a run will read: the pre-check printed before it starts."""

    bag: Path
    topics: SensorTopics
    lidar_frame: str | None
    imu_frame: str | None
    T_imu_lidar: np.ndarray | None
    lidar_only: bool

    def format(self) -> str:
        lines = [f"bag     {self.bag}", f"lidar   {self.topics.lidar}"]
        lines.append(f"imu     {self.topics.imu or '(none: lidar-only odometry)'}")
        lines.append(f"camera  {self.topics.camera or '(none)'}")
        if self.T_imu_lidar is not None:
            t = self.T_imu_lidar[:3, 3]
            where = f"t = [{t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}] m"
            lines.append(f"extrinsic {self.imu_frame} <- {self.lidar_frame}: {where}")
        return "\n".join(lines)


@dataclass
class MapRun:
    """A finished (or interrupted) run: its results and where they were written."""

    output: Path
    plan: MapPlan
    sweeps: list[SweepResult] = field(default_factory=list)
    trajectory: Trajectory | None = None
    keyframes: int = 0
    loop_closures: int = 0
    map_points: int = 0
    wall_s: float = 0.0
    interrupted: bool = False

    @property
    def failed_registrations(self) -> int:
        return sum(1 for s in self.sweeps[1:] if not s.registered)

    @property
    def sweeps_per_s(self) -> float:
        return len(self.sweeps) / self.wall_s if self.wall_s > 0 else 0.0

    def format(self) -> str:
        state = "interrupted after" if self.interrupted else "mapped"
        traj = self.trajectory
        length = float(np.sum(np.linalg.norm(np.diff(traj.poses[:, :3, 3], axis=0), axis=1))) if traj else 0.0
        return "\n".join(
            [
                f"{state} {len(self.sweeps)} sweeps in {self.wall_s:.1f} s "
                f"({self.sweeps_per_s:.1f} sweeps/s)",
                f"  trajectory {length:.1f} m, {self.keyframes} keyframes, "
                f"{self.loop_closures} loop closures, {self.failed_registrations} failed registrations",
                f"  map {self.map_points} points",
                f"  outputs in {self.output}: poses_tum.txt poses_kitti.txt map.pcd config.yaml timing.csv",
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
    lidar_frame = _first_frame_id(bag, topics.lidar)
    imu_frame = _first_frame_id(bag, topics.imu) if topics.imu else None
    T_imu_lidar = None
    if imu_frame is not None and lidar_frame != imu_frame:
        try:
            T_imu_lidar = bag.transform_tree().lookup(imu_frame, lidar_frame)
        except BagError:
            log.warning("no /tf_static transform %s -> %s: assuming identity", imu_frame, lidar_frame)
    return MapPlan(bag.path, topics, lidar_frame, imu_frame, T_imu_lidar, topics.imu is None)


def _first_frame_id(bag: BagReader, topic: str) -> str | None:
    for _, _, msg in bag.messages([topic]):
        return msg.header.frame_id.lstrip("/")
    return None


def run_map(
    bag_path: str | Path,
    output: str | Path,
    cfg: Config | None = None,
    *,
    max_frames: int | None = None,
    progress: bool = False,
    on_plan: Callable[[MapPlan], None] | None = None,
    frames: Callable[[Iterable[Frame]], Iterator[Frame]] | None = None,
) -> MapRun:
    """Map ``bag_path`` into ``output``; see the module doc for the files written.

    ``on_plan`` is called with the pre-check before the loop starts; ``frames`` may wrap the
    frame iterator (tests use it to interrupt a run).
    """
    cfg = cfg or Config()
    out = Path(output)
    with open_bag(bag_path) as bag:
        plan = plan_run(bag, cfg)
        if on_plan is not None:
            on_plan(plan)
        odometry = Odometry(cfg.slam, plan.T_imu_lidar, use_imu=not plan.lidar_only)
        run = MapRun(out, plan)
        source: Iterable[Frame] = iter_frames(
            bag, plan.topics.lidar, plan.topics.imu, None, cfg.io.max_image_offset_s, cfg.io.max_latency_s
        )
        if frames is not None:
            source = frames(source)
        started = time.perf_counter()
        with graceful_interrupt() as stop:
            try:
                _loop(odometry, source, run, max_frames, progress, stop)
            except KeyboardInterrupt:  # a second Ctrl-C, or one raised while reading the bag
                run.interrupted = True
        run.interrupted = run.interrupted or stop.requested
        run.wall_s = time.perf_counter() - started
    if not run.sweeps:
        raise RugslamError(f"{bag_path}: no sweep was processed, nothing to write")
    _write_outputs(odometry, run, cfg)
    return run


def _loop(
    odometry: Odometry,
    frames: Iterable[Frame],
    run: MapRun,
    max_frames: int | None,
    progress: bool,
    stop: StopRequest,
) -> None:
    """Process frames until the bag ends, ``max_frames`` are done, or Ctrl-C asks to stop
    (checked between frames, so the odometry's state is always whole)."""
    from tqdm import tqdm

    bar = tqdm(total=max_frames, unit="sweep", desc="map", disable=not progress)
    try:
        for frame in frames:
            if stop.requested or (max_frames is not None and len(run.sweeps) >= max_frames):
                break
            run.sweeps.append(odometry.process(frame))
            bar.update(1)
    finally:
        bar.close()


def _write_outputs(odometry: Odometry, run: MapRun, cfg: Config) -> None:
    out = run.output
    out.mkdir(parents=True, exist_ok=True)
    run.trajectory = odometry.trajectory()
    write_tum(out / "poses_tum.txt", run.trajectory)
    write_kitti(out / "poses_kitti.txt", run.trajectory)
    grid = VoxelMap(cfg.slam.map_export_voxel_m)
    for kf in odometry.keyframe_list:
        grid.add(transform_points(kf.T_map_lidar, kf.map_points))
    write_pcd(out / "map.pcd", grid.points)
    write_config(cfg, out / "config.yaml")
    atomic_write_text(out / "timing.csv", timing_csv(run.sweeps))
    run.keyframes = len(odometry.keyframe_list)
    run.loop_closures = len(odometry.loop_closures)
    run.map_points = len(grid)


def timing_csv(sweeps: list[SweepResult]) -> str:
    """CSV text, one row per sweep (see TIMING_COLUMNS)."""
    rows = [",".join(TIMING_COLUMNS)]
    for s in sweeps:
        t = s.timing_ms
        rows.append(
            f"{s.index},{s.stamp_ns},{s.num_points},{s.num_source},{int(s.keyframe)},{int(s.registered)},"
            f"{s.inlier_fraction:.3f},{t['deskew']:.2f},{t['registration']:.2f},{t['graph']:.2f},"
            f"{t['map']:.2f},{sum(t.values()):.2f}"
        )
    return "\n".join(rows) + "\n"
