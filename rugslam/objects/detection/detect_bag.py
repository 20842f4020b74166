"""`rugslam detect BAG -o OUT`: every sweep's detections into OUT/detections_lidar.csv (and
OUT/detections_image.csv with a camera detector, ``camera.detector: onnx``).

Columns: ``stamp_ns,frame,class,score,x,y,z,length,width,height,yaw`` — the sweep's header
stamp (its start), its 0-based index in the bag, ``person`` / ``trolley`` (``other`` once the
static map decides movers, see rugslam.objects.detection.lidar), the classifier probability,
and the box in the lidar frame (m, rad). Sweeps are used as recorded: without odometry
there is no motion to deskew them with (at walking speeds the distortion is centimetres).

Without poses each sweep is classified alone. Given a TUM file of each sweep's pose
(``poses``: a `rugslam map` run's poses_tum.txt, a simulator's lidar_poses_tum.txt), the
scene's memory runs too (rugslam.objects.detection.context): clusters that stood there long
before are not persons or trolleys, clutter that moved into free space is written as
``other``. No tracker runs here, so a person standing longer than
``detection.context.static_min_age_s`` is dropped (`rugslam map` exempts moved tracks).

The image file (:mod:`rugslam.objects.detection.camera`) has the columns
``stamp_ns,frame,class,score,u_min,v_min,u_max,v_max``: the same sweep keys, and the boxes (px)
found in the image matched to that sweep by stamp (``io.max_image_offset_s``). It is written
whenever a camera detector runs; a bag whose camera cannot be used runs lidar-only (one
warning) and writes no image file.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.config import Config
from rugslam.errors import BagError
from rugslam.io.poses import PoseFileError
from rugslam.types import NS_PER_S, Detection, Sweep, Trajectory

log = logging.getLogger(__name__)

CSV_HEADER = "stamp_ns,frame,class,score,x,y,z,length,width,height,yaw"
#: The image detections' file in OUT (columns: rugslam.objects.detection.camera.CSV_HEADER).
IMAGE_CSV = "detections_image.csv"


@dataclass
class DetectRun:
    """What `rugslam detect` did (``images`` is None where no camera detector ran)."""

    output: Path
    sweeps: int = 0
    detections: int = 0
    empty_sweeps: int = 0
    wall_s: float = 0.0
    images: int | None = None  # sweeps with an image that was searched
    image_detections: int = 0

    def format(self) -> str:
        rate = self.sweeps / self.wall_s if self.wall_s > 0 else 0.0
        text = (
            f"detected {self.detections} objects in {self.sweeps} sweeps ({rate:.1f} sweeps/s), "
            f"{self.empty_sweeps} sweeps without points; wrote {self.output / 'detections_lidar.csv'}"
        )
        if self.images is not None:
            text += (
                f"\ndetected {self.image_detections} objects in the images of {self.images} sweeps; "
                f"wrote {self.output / IMAGE_CSV}"
            )
        return text


def iter_bag_sweeps(bag_path: str | Path, lidar_topic: str | None = None) -> Iterator[Sweep]:
    """Every sweep of a bag's lidar topic (found by type unless given), in stamp order."""
    from rugslam.io.bag_reader import open_bag
    from rugslam.io.frames import find_topics, iter_frames

    with open_bag(bag_path) as bag:
        topic = find_topics(bag, lidar_topic).lidar
        if topic is None:
            raise BagError(f"{bag_path}: no lidar topic (sensor_msgs/PointCloud2) in the bag")
        for frame in iter_frames(bag, topic, None):
            yield frame.sweep


def csv_rows(frame: int, detections: list[Detection]) -> list[str]:
    """CSV lines (no header) of one sweep's detections."""
    from rugslam.objects.detection.lidar import CLASS_OF_ID

    rows = []
    for d in detections:
        c, s = d.box.center, d.box.size
        rows.append(
            f"{d.stamp_ns},{frame},{CLASS_OF_ID[d.class_id]},{d.score:.4f},{c[0]:.3f},{c[1]:.3f},{c[2]:.3f},"
            f"{s[0]:.3f},{s[1]:.3f},{s[2]:.3f},{d.box.yaw:.4f}"
        )
    return rows


#: s, largest difference between a sweep's stamp and the pose given for it
POSE_TOLERANCE_S = 0.005


def sweep_pose(trajectory: Trajectory, stamp_ns: int, index: int, source: str | Path) -> np.ndarray:
    """(4, 4) the pose of the sweep at ``stamp_ns`` (the nearest within POSE_TOLERANCE_S)."""
    k = int(np.argmin(np.abs(trajectory.stamps_ns - stamp_ns))) if len(trajectory.stamps_ns) else -1
    if k < 0 or abs(int(trajectory.stamps_ns[k]) - stamp_ns) > POSE_TOLERANCE_S * NS_PER_S:
        ms = POSE_TOLERANCE_S * 1e3
        raise PoseFileError(f"{source}: no pose within {ms:g} ms of sweep {index}'s stamp")
    return trajectory.poses[k]


def detect_bag(
    bag_path: str | Path,
    output: str | Path,
    cfg: Config | None = None,
    lidar_topic: str | None = None,
    max_frames: int | None = None,
    progress: bool = False,
    poses: str | Path | None = None,
) -> DetectRun:
    """Detect objects in every sweep of ``bag_path`` (and its matched image, with a camera
    detector); write OUT/detections_lidar.csv (and OUT/detections_image.csv) atomically.
    ``poses``: a TUM file with each sweep's T_map_lidar, for the scene's memory (module doc)."""
    from tqdm import tqdm

    from rugslam.io.bag_reader import open_bag
    from rugslam.io.files import atomic_write_text
    from rugslam.io.frames import find_topics, iter_frames
    from rugslam.io.output_set import check_output_dir
    from rugslam.objects.detection.camera import ImageDetectionsCsv, camera_stage, make_image_detector
    from rugslam.objects.detection.lidar import LidarDetector
    from rugslam.threads import single_threaded_blas

    cfg = cfg or Config()
    out = check_output_dir(output)
    detector = LidarDetector(cfg.detection)  # a bad weights file fails here, before the bag is read
    context = None
    if poses is not None:  # a missing or malformed pose file fails here too
        from rugslam.io.poses import read_tum
        from rugslam.objects.detection.context import ContextDetector

        trajectory = read_tum(poses)
        context = ContextDetector(cfg.detection, detector)
    image_detector = make_image_detector(cfg.camera)  # and so does a missing or corrupt ONNX model
    run = DetectRun(out)
    rows = [CSV_HEADER]
    image_rows = ImageDetectionsCsv()
    started = time.perf_counter()
    bar = tqdm(total=max_frames, unit="sweep", desc="detect", disable=not progress)
    with open_bag(bag_path) as bag, single_threaded_blas():  # as rugslam map runs
        io, cam = cfg.io, image_detector is not None  # a camera topic named in io is checked only if used
        topics = find_topics(
            bag, lidar_topic or io.lidar_topic, None, io.camera_topic if cam else None,
            io.camera_info_topic if cam else None,
        )  # fmt: skip
        if topics.lidar is None:
            raise BagError(f"{bag_path}: no lidar topic (sensor_msgs/PointCloud2) in the bag")
        camera = camera_stage(bag, topics, cfg.camera, image_detector)
        if camera.enabled:
            run.images = 0
        image_topic = topics.camera if camera.enabled else None
        frames = iter_frames(bag, topics.lidar, None, image_topic, io.max_image_offset_s, io.max_latency_s)
        try:
            for index, frame in enumerate(frames):
                if max_frames is not None and index >= max_frames:
                    break
                sweep = frame.sweep
                run.sweeps += 1
                bar.update(1)
                found_image = camera.detect(frame.image)
                if found_image is not None:
                    run.images = (run.images or 0) + 1
                    run.image_detections += len(found_image)
                    image_rows.add(sweep.stamp_ns, index, found_image)
                if len(sweep) == 0:
                    run.empty_sweeps += 1
                    if run.empty_sweeps == 1:
                        log.warning("%s: sweep %d has no valid point (further ones counted)", bag_path, index)
                    continue
                if context is not None:
                    T = sweep_pose(trajectory, sweep.stamp_ns, index, poses)
                    found = context.detect(sweep.xyz, sweep.stamp_ns, T)
                else:
                    found = detector.detect(sweep.xyz, sweep.stamp_ns)
                run.detections += len(found)
                rows += csv_rows(index, found)
        finally:
            bar.close()
    run.wall_s = time.perf_counter() - started
    if run.sweeps == 0:
        raise BagError(f"{bag_path}: the lidar topic has no sweep")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "detections_lidar.csv", "\n".join(rows) + "\n")
    if run.images is not None:
        image_rows.write(out / IMAGE_CSV)
    return run
