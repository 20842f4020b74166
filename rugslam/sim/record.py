"""Run a scenario and record it: the bag (OUT/bag) and the exact ground truth (OUT/ground_truth).

Bag topics: /lidar/points (PointCloud2 x y z intensity ring time, stamped at the sweep start),
/camera/image_raw (rgb8) and /camera/camera_info at sweep starts, /imu/data, /tf_static
(base_link -> lidar, imu, camera) and /ground_truth/odom (T_map_base_link at sweep starts,
twist in base_link).

Ground truth (see :mod:`rugslam.sim.groundtruth`): lidar_poses_tum.txt (T_map_lidar at each
sweep stamp), imu_poses_tum.txt (T_map_imu at each IMU sample), objects.csv, labels/,
classes.yaml, and scenario.yaml, the effective scenario (seed and duration included) that
reproduces the run. Both folders are one output set (:class:`rugslam.io.output_set.OutputSet`):
staged in ``.OUT.<random>.tmp`` beside OUT and moved in together when complete, so an
interrupted or killed run leaves the previous bag and ground truth (or none), never half of
one; the next run removes what a killed run left. Other entries of OUT are not touched.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from rugslam.config import validate
from rugslam.errors import UsageError
from rugslam.interrupt import StopRequest, graceful_interrupt
from rugslam.io.bag_writer import BagWriter
from rugslam.io.output_set import OutputSet, check_output_dir
from rugslam.io.poses import format_tum
from rugslam.sim import groundtruth
from rugslam.sim.camera import Rendering
from rugslam.sim.imu import simulate_imu
from rugslam.sim.lidar import LidarScan
from rugslam.sim.rig import BASE_FRAME, MAP_FRAME
from rugslam.sim.scenario import Scenario, scenario_yaml
from rugslam.sim.simulator import Simulation, build, stream
from rugslam.types import Trajectory

LIDAR_TOPIC = "/lidar/points"
IMAGE_TOPIC = "/camera/image_raw"
CAMERA_INFO_TOPIC = "/camera/camera_info"
IMU_TOPIC = "/imu/data"
ODOM_TOPIC = "/ground_truth/odom"


@dataclass
class RecordSummary:
    """What a recording produced."""

    scenario: str
    seed: int
    duration_s: float  # simulated time recorded (less than asked when interrupted)
    sweeps: int
    images: int
    imu_samples: int
    points: int
    actors: int
    max_slope_deg: float
    output: Path
    bag: Path
    build_s: float  # wall time to build the world
    wall_s: float  # wall time of the whole run
    interrupted: bool = False  # stopped early by Ctrl-C; outputs hold the sweeps done

    @property
    def sweeps_per_s(self) -> float:
        """Simulated sweeps per wall-clock second, world building excluded."""
        loop = self.wall_s - self.build_s
        return self.sweeps / loop if loop > 0 else float("inf")

    def format(self) -> str:
        return "\n".join(
            [
                f"scenario {self.scenario} (seed {self.seed}): {self.duration_s:.1f} s simulated "
                f"in {self.wall_s:.1f} s (world {self.build_s:.1f} s, then {self.sweeps_per_s:.2f} sweeps/s)",
                f"  {self.sweeps} sweeps ({self.points / max(self.sweeps, 1):.0f} points each), "
                f"{self.images} images, {self.imu_samples} IMU samples, {self.actors} actors, "
                f"steepest terrain {self.max_slope_deg:.0f} deg",
                f"  bag:          {self.bag}",
                f"  ground truth: {self.output / 'ground_truth'}",
            ]
            + (["  interrupted: the outputs hold the sweeps simulated so far"] if self.interrupted else [])
        )


def record(
    scenario: Scenario,
    out_dir: str | Path,
    *,
    duration_s: float | None = None,
    seed: int | None = None,
    fmt: str = "mcap",
    progress: bool = True,
) -> RecordSummary:
    """Simulate ``scenario`` (for ``duration_s``, with ``seed`` if given) into ``out_dir``.

    ``out_dir`` and the values are checked before the world is built (OutputError,
    ConfigError, UsageError: one line each).
    """
    started = time.perf_counter()
    scenario = with_overrides(scenario, duration_s=duration_s, seed=seed)
    out = check_output_dir(out_dir)  # creates missing parents: only once the values are good
    with graceful_interrupt() as stop:  # a Ctrl-C while the world is built stops before sweep 0
        sim = build(scenario)
        build_s = time.perf_counter() - started
        bag_name = Path("bag") / f"{scenario.name}.bag" if fmt == "ros1" else Path("bag")
        with OutputSet(out) as staged, BagWriter(staged / str(bag_name), fmt) as bag:
            gt = staged / "ground_truth"
            (gt / "labels").mkdir(parents=True)
            counts = _record_into(sim, bag, gt, progress, stop)
            if counts["sweeps"] == 0:  # stopped before the first sweep: keep the previous set
                raise KeyboardInterrupt
            # scenario.yaml stays the scenario that was asked for: an interrupted run is a
            # prefix of the run it reproduces.
            gt.joinpath("classes.yaml").write_text(groundtruth.classes_yaml())
            gt.joinpath("scenario.yaml").write_text(scenario_yaml(scenario))

    recorded_s = min(scenario.duration_s, counts["sweeps"] / scenario.sensors.lidar.rate_hz)
    return RecordSummary(
        scenario=scenario.name,
        seed=scenario.seed,
        duration_s=recorded_s if stop.requested else scenario.duration_s,
        sweeps=counts["sweeps"],
        images=counts["images"],
        imu_samples=counts["imu"],
        points=counts["points"],
        actors=len(sim.actors),
        max_slope_deg=sim.terrain.max_slope_deg,
        output=out,
        bag=out / bag_name,
        build_s=build_s,
        wall_s=time.perf_counter() - started,
        interrupted=stop.requested,
    )


def with_overrides(scenario: Scenario, *, duration_s: float | None, seed: int | None) -> Scenario:
    """``scenario`` with the given duration and seed, validated (one line per problem).

    A duration must give at least one lidar sweep; the upper bound (MAX_DURATION_S in the
    scenario model) keeps the precomputed trajectories within memory.
    """
    updates: dict[str, float | int] = {}
    if seed is not None:
        updates["seed"] = seed
    if duration_s is not None:
        updates["duration_s"] = duration_s
    scenario = validate(Scenario, {**scenario.model_dump(), **updates}, "scenario")  # type: ignore[assignment]
    period = 1.0 / scenario.sensors.lidar.rate_hz
    if scenario.duration_s + 1e-9 < period:
        raise UsageError(f"duration {scenario.duration_s:g} s is shorter than one lidar sweep ({period:g} s)")
    return scenario


def _record_into(
    sim: Simulation, bag: BagWriter, gt: Path, progress: bool, stop: StopRequest
) -> dict[str, int]:
    """Write every message and the ground truth files (into the temporary folder ``gt``).

    A stop request ends the recording after the sweep in progress: bag and ground truth then
    hold the same sweeps, and the IMU runs up to the next sweep's start.
    """
    spec = sim.scenario.sensors
    rig = sim.rig
    bag.write_tf_static(rig.static_transforms(), sim.stamp_ns(0.0))

    imu_t = sim.imu_times_s()
    imu_stamps = np.asarray(sim.stamp_ns(imu_t))
    imu = simulate_imu(
        sim.robot, rig.T_base_imu, spec.imu, imu_t, imu_stamps, stream(sim.scenario.seed, "imu")
    )
    imu_poses = sim.robot.poses(imu_t) @ rig.T_base_imu

    sweep_t = np.array([sim.sweep_start_s(k) for k in range(sim.n_sweeps)])
    sweep_stamps = np.asarray(sim.stamp_ns(sweep_t))
    base = sim.robot.state(sweep_t)
    base_poses = base.poses()
    centres, yaws = sim.actors.boxes(sweep_t)

    rows: list[str] = [groundtruth.OBJECTS_HEADER]
    counts = {"images": 0, "points": 0, "imu": 0, "sweeps": 0}
    next_imu = 0
    for k in tqdm(range(sim.n_sweeps), desc=f"sim {sim.scenario.name}", unit="sweep", disable=not progress):
        if stop.requested:
            break
        t, stamp = float(sweep_t[k]), int(sweep_stamps[k])
        scan = sim.lidar.scan(
            sim.world, sim.actors, sim.robot, t, stamp, stream(sim.scenario.seed, "lidar", k)
        )
        rendering = None
        if spec.camera.enabled and k % spec.camera.every_n_sweeps == 0:
            rendering = sim.camera.render(sim.world, sim.actors, sim.robot, t, stamp)
            bag.write_camera_info(CAMERA_INFO_TOPIC, stamp, sim.camera.info)
            bag.write_image(IMAGE_TOPIC, rendering.image)
            counts["images"] += 1
        bag.write_sweep(LIDAR_TOPIC, scan.sweep)
        R = base.rotation[k]
        bag.write_odometry(
            ODOM_TOPIC,
            stamp,
            base_poses[k],
            MAP_FRAME,
            BASE_FRAME,
            linear_velocity=R.T @ base.velocity[k],
            angular_velocity=base.angular_velocity[k],
        )
        # IMU samples up to the next sweep start (the last sweep takes the rest)
        end = len(imu) if k == sim.n_sweeps - 1 else int(np.searchsorted(imu_stamps, sweep_stamps[k + 1]))
        if end > next_imu:
            bag.write_imu(IMU_TOPIC, _slice(imu, next_imu, end))
            next_imu = end
        counts["imu"] = next_imu

        labels = _labels(sim, scan)
        labels.astype("<u4").tofile(gt / "labels" / f"{k:06d}.label")
        rows += _object_rows(sim, k, stamp, scan, rendering, centres[k], yaws[k])
        counts["points"] += len(scan.sweep)
        counts["sweeps"] = k + 1

    n, m = counts["sweeps"], counts["imu"]
    lidar_poses = base_poses[:n] @ rig.T_base_lidar
    gt.joinpath("lidar_poses_tum.txt").write_text(format_tum(Trajectory(sweep_stamps[:n], lidar_poses)))
    gt.joinpath("imu_poses_tum.txt").write_text(format_tum(Trajectory(imu_stamps[:m], imu_poses[:m])))
    gt.joinpath("objects.csv").write_text("\n".join(rows) + "\n")
    return counts


def _slice(imu, start: int, end: int):
    return type(imu)(
        imu.stamps_ns[start:end],
        imu.angular_velocity[start:end],
        imu.linear_acceleration[start:end],
        imu.frame_id,
    )


def _labels(sim: Simulation, scan: LidarScan) -> np.ndarray:
    """Per-point labels: class | instance << 16 (instance = actor id, 0 for the static world)."""
    instance_of = np.array([0] + [a.instance for a in sim.actors.actors])
    return groundtruth.encode_labels(scan.semantic, instance_of[scan.actor + 1])


def _object_rows(
    sim: Simulation,
    k: int,
    stamp: int,
    scan: LidarScan,
    rendering: Rendering | None,
    centres: np.ndarray,
    yaws: np.ndarray,
) -> list[str]:
    """objects.csv lines of every actor at sweep k's stamp."""
    hits = np.bincount(scan.actor + 1, minlength=len(sim.actors) + 1)[1:]
    boxes = [None] * len(sim.actors)
    if rendering is not None:
        boxes = sim.camera.visible_boxes(rendering, sim.actors, centres, yaws)
    rows = []
    for m, actor in enumerate(sim.actors.actors):
        box2d = boxes[m]
        visible = box2d is not None
        row = groundtruth.ObjectRow(
            stamp,
            k,
            actor.instance,
            actor.semantic,
            centres[m],
            actor.size,
            float(yaws[m]),
            int(hits[m]),
            visible,
            box2d,
        )
        rows.append(row.format())
    return rows
