"""Run the trackers over a folder in the KITTI tracking layout and write KITTI result files.

Layout: calib/SSSS.txt, detections/pointrcnn_3d/CLASS/SSSS.txt, detections/rrc_2d/CLASS/SSSS.txt,
label_02/ (optional, only used to know a sequence's length). Each class is tracked by its own
tracker (the detections come per class); both classes go to one OUT/SSSS.txt with ids unique in
the file. KITTI boxes carry no ego-motion, so tracking runs in the sensor frame, at 10 Hz.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.config import TrackingConfig
from rugslam.geometry import wrap_angle
from rugslam.io import kitti_tracking as kt
from rugslam.io.output_set import check_output_dir
from rugslam.objects.tracking.ab3dmot import Ab3dmot, Ab3dmotSettings
from rugslam.objects.tracking.fusion import FusionTracker
from rugslam.objects.tracking.offline import fill_gaps
from rugslam.objects.tracking.projection import Projector, projected_box2d
from rugslam.types import FrameDetections, TrackReport

METHODS = ("rugslam", "ab3dmot")
FRAME_NS = 100_000_000  # KITTI tracking runs at 10 Hz
CLASS_IDS = {"Car": 10, "Pedestrian": 30}  # SemanticKITTI ids (car, person)
NO_3D_LOCATION_M = -1000.0  # KITTI's location of a result row without a 3D box (2D only)


def ground_projector(calib: kt.KittiCalib) -> Projector:
    """Pixels of ground-frame points (the trackers' frame for KITTI) in image_02."""

    def project(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return calib.project_camera(np.asarray(xyz, float).reshape(-1, 3) @ kt.R_GROUND_CAM)

    return project


@dataclass
class SequenceInput:
    """One class's detections of one sequence, as tracker frames."""

    frames: list[FrameDetections]
    type_name: str


def load_sequence(data_dir: Path, seq: str, type_name: str, use_camera: bool) -> SequenceInput:
    lidar_path = data_dir / "detections" / "pointrcnn_3d" / type_name / f"{seq}.txt"
    lidar = kt.read_lidar_detections(lidar_path, type_name)
    image = None
    if use_camera:
        image = kt.read_image_detections(data_dir / "detections" / "rrc_2d" / type_name / f"{seq}.txt")
    n_frames = int(max(lidar.frame.max(initial=-1), -1 if image is None else image.frame.max(initial=-1))) + 1
    label = data_dir / "label_02" / f"{seq}.txt"
    if label.is_file():
        n_frames = max(n_frames, int(kt.read_objects(label).frame.max(initial=-1)) + 1)
    boxes = kt.camera_to_ground(lidar.dims, lidar.loc, lidar.rotation_y)
    cid = CLASS_IDS.get(type_name, 0)
    frames = []
    for f in range(n_frames):
        sel = lidar.frame == f
        fd = FrameDetections(
            f * FRAME_NS, boxes[sel], lidar.score[sel], np.full(int(sel.sum()), cid, np.int64)
        )
        if image is not None:
            isel = image.frame == f
            fd.image_boxes, fd.image_scores = image.box2d[isel], image.score[isel]
        frames.append(fd)
    return SequenceInput(frames, type_name)


def make_tracker(method: str, cfg: TrackingConfig, type_name: str, project: Projector, use_camera: bool):
    if method == "rugslam":
        names = {cid: name.lower() for name, cid in CLASS_IDS.items()}  # entries of cfg.classes
        image_class = CLASS_IDS.get(type_name) if use_camera else None
        return FusionTracker(cfg, project if use_camera else None, names, image_class)
    if method == "ab3dmot":
        size = (cfg.image_width_px, cfg.image_height_px)
        return Ab3dmot(Ab3dmotSettings.for_class(cfg, type_name), project, size)
    raise kt.KittiFormatError(f"unknown tracking method {method!r} (choose from {', '.join(METHODS)})")


def run_tracker(tracker, frames: Sequence[FrameDetections]) -> tuple[list[TrackReport], float]:
    """Reports of every frame and the seconds the tracker alone took."""
    reports = []
    t0 = time.perf_counter()
    for fd in frames:
        reports.append(tracker.step(fd))
    return reports, time.perf_counter() - t0


def reports_to_kitti(
    reports: Sequence[TrackReport],
    type_name: str,
    id_offset: int,
    project: Projector,
    image_size: tuple[int, int],
) -> kt.KittiObjects:
    """Result rows; a track without an image box gets its projected 3D box, clipped to the image."""
    rows = []
    for k, rep in enumerate(reports):
        if len(rep.ids) == 0:
            continue
        dims, loc, ry = kt.ground_to_camera(rep.boxes)
        n = len(rep.ids)
        # image-only tracks have no 3D box: KITTI's values for "none" (dims -1, location -1000)
        no3d = np.isnan(rep.boxes).any(axis=1)
        dims[no3d], loc[no3d], ry[no3d] = -1.0, NO_3D_LOCATION_M, -10.0
        box2d = rep.box2d.copy()
        missing = np.isnan(box2d).any(axis=1)
        box2d[missing] = projected_box2d(np.nan_to_num(rep.boxes[missing]), project, *image_size)
        box2d = np.nan_to_num(box2d, nan=-1.0)  # behind the camera: KITTI's "no 2D box"
        rows.append(
            kt.KittiObjects(
                frame=np.full(n, k, np.int64),
                track_id=rep.ids + id_offset,
                type=np.full(n, type_name),
                truncated=np.zeros(n),
                occluded=np.zeros(n, int),
                alpha=wrap_angle(ry - np.arctan2(loc[:, 0], loc[:, 2])),
                box2d=box2d,
                dims=dims,
                loc=loc,
                rotation_y=ry,
                score=rep.scores,
            )
        )
    return kt.KittiObjects.concat(rows)


@dataclass
class TrackingRun:
    """What `rugslam track kitti` did."""

    sequences: list[str]
    frames: int
    tracker_seconds: float

    @property
    def fps(self) -> float:
        return self.frames / self.tracker_seconds if self.tracker_seconds > 0 else float("inf")

    def format(self) -> str:
        return (
            f"tracked {len(self.sequences)} sequences, {self.frames} frames x classes; "
            f"tracker alone {self.fps:.0f} frames/s"
        )


def track_sequence(
    data_dir: Path,
    seq: str,
    classes: Sequence[str],
    method: str,
    use_camera: bool,
    cfg: TrackingConfig,
    offline_gap_frames: int = 0,
) -> tuple[kt.KittiObjects, int, float]:
    """Track every class of one sequence: its result rows, frames processed, tracker seconds.

    ``offline_gap_frames`` > 0: the offline output of :func:`offline.fill_gaps` (not online).
    """
    project = ground_projector(kt.read_calib(data_dir / "calib" / f"{seq}.txt"))
    parts, frames, seconds, offset = [], 0, 0.0, 0
    for type_name in classes:
        inp = load_sequence(data_dir, seq, type_name, use_camera)
        tracker = make_tracker(method, cfg, type_name, project, use_camera)
        reports, dt = run_tracker(tracker, inp.frames)
        reports = fill_gaps(reports, offline_gap_frames)
        objs = reports_to_kitti(
            reports, type_name, offset, project, (cfg.image_width_px, cfg.image_height_px)
        )
        offset = int(objs.track_id.max(initial=offset)) + 1
        parts.append(objs)
        frames += len(inp.frames)
        seconds += dt
    return kt.KittiObjects.concat(parts), frames, seconds


def track_kitti(
    data_dir: str | Path,
    out_dir: str | Path,
    seqs: Sequence[str] | None = None,
    classes: Sequence[str] = ("Car", "Pedestrian"),
    method: str = "rugslam",
    use_camera: bool = True,
    cfg: TrackingConfig | None = None,
    offline_gap_frames: int = 0,
) -> TrackingRun:
    """Track the sequences of ``data_dir`` and write OUT/SSSS.txt for each.

    ``offline_gap_frames`` > 0 writes the offline output instead of the online tracker's: each
    track's gaps of at most that many frames filled by interpolation (:mod:`offline`).
    """
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    cfg = cfg or TrackingConfig()
    if method not in METHODS:
        raise kt.KittiFormatError(f"unknown tracking method {method!r} (choose from {', '.join(METHODS)})")
    if offline_gap_frames < 0:
        raise kt.KittiFormatError(f"--offline-gap-frames must be 0 or more, got {offline_gap_frames}")
    # before any tracking. Not an output set: runs of single sequences may share one folder.
    check_output_dir(out_dir)
    found = kt.find_sequences(data_dir)
    seqs = list(seqs) if seqs else found
    missing = sorted(set(seqs) - set(found))
    if missing:
        raise kt.KittiFormatError(f"{data_dir}: no calibration for sequence(s) {', '.join(missing)}")
    total_frames, total_s = 0, 0.0
    for seq in seqs:
        objs, frames, seconds = track_sequence(
            data_dir, seq, classes, method, use_camera, cfg, offline_gap_frames
        )
        kt.write_objects(out_dir / f"{seq}.txt", objs)
        total_frames += frames
        total_s += seconds
    return TrackingRun(list(seqs), total_frames, total_s)
