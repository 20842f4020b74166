"""KITTI tracking files: labels / results, PointRCNN and RRC detections, calibration.

KITTI boxes live in the rectified camera frame (x right, y down, z forward): location is the
bottom-face centre, dimensions are h, w, l and ``rotation_y`` turns about the camera's y axis
(0 = heading along +x). The trackers work in a z-up frame (REP-103 style, the "ground" frame
here: x forward = camera z, y left = -camera x, z up = -camera y); :func:`camera_to_ground`
and :func:`ground_to_camera` convert box arrays (x, y, z, yaw, l, w, h; centre of the box).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError
from rugslam.geometry import wrap_angle
from rugslam.io.files import atomic_write_text

#: KITTI image_02 size used to clip projected boxes when a sequence gives no image (px).
IMAGE_SIZE = (1242, 375)

#: Ground frame (z up) from rectified camera frame: x_g = z_c, y_g = -x_c, z_g = -y_c.
R_GROUND_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: PointRCNN type ids in the detection files.
DETECTION_TYPE_IDS = {1: "Pedestrian", 2: "Car", 3: "Cyclist"}


class KittiFormatError(RugslamError):
    """A KITTI tracking file is missing or malformed."""


@dataclass
class KittiObjects:
    """Rows of a KITTI tracking label or result file, column by column."""

    frame: np.ndarray  # (N,) int64
    track_id: np.ndarray  # (N,) int64, -1 for DontCare
    type: np.ndarray  # (N,) str: Car, Van, Pedestrian, DontCare, ...
    truncated: np.ndarray  # (N,) float
    occluded: np.ndarray  # (N,) int
    alpha: np.ndarray  # (N,) rad
    box2d: np.ndarray  # (N, 4) left, top, right, bottom, px
    dims: np.ndarray  # (N, 3) h, w, l, m
    loc: np.ndarray  # (N, 3) x, y, z (bottom centre, camera frame), m
    rotation_y: np.ndarray  # (N,) rad
    score: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,), results only

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def select(self, mask: np.ndarray) -> KittiObjects:
        return KittiObjects(**{k: v[mask] for k, v in vars(self).items()})

    @staticmethod
    def empty() -> KittiObjects:
        z = np.zeros(0)
        return KittiObjects(
            z.astype(np.int64), z.astype(np.int64), z.astype(str), z, z.astype(int), z,
            np.zeros((0, 4)), np.zeros((0, 3)), np.zeros((0, 3)), z, z,
        )  # fmt: skip

    @staticmethod
    def concat(parts: list[KittiObjects]) -> KittiObjects:
        parts = [p for p in parts if len(p)] or [KittiObjects.empty()]
        return KittiObjects(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in vars(parts[0])})


#: Largest frame number accepted: 100000 frames are 2.8 h at 10 Hz (KITTI sequences have up to
#: ~1100). Trackers step through every frame up to the last one, so one stray large number
#: (a detection at frame 99999999) would otherwise mean hours of work and gigabytes.
MAX_FRAME = 100_000


def _frames(values: np.ndarray, path: Path) -> np.ndarray:
    """Frame numbers of a file as int64: whole, non-negative and at most MAX_FRAME."""
    bad = ~np.isfinite(values) | (values < 0) | (values != np.round(values)) | (values > MAX_FRAME)
    if np.any(bad):
        value = values[np.argmax(bad)]
        raise KittiFormatError(
            f"{path}: frame number {value:g} is not a whole number in 0..{MAX_FRAME} "
            f"(row {int(np.argmax(bad)) + 1})"
        )
    return values.astype(np.int64)


def _read_rows(path: Path, sep: str | None) -> list[list[str]]:
    if not path.is_file():
        raise KittiFormatError(f"KITTI file not found: {path}")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise KittiFormatError(f"{path}: not a text (UTF-8) file") from exc
    rows = [line.split(sep) for line in lines if line.strip()]
    return [[c.strip() for c in r] for r in rows]


def read_objects(path: str | Path) -> KittiObjects:
    """Read a KITTI tracking label (17 columns) or result file (18, with score)."""
    path = Path(path)
    rows = _read_rows(path, None)
    if not rows:
        return KittiObjects.empty()
    n_cols = {len(r) for r in rows}
    if not n_cols <= {17, 18}:
        raise KittiFormatError(f"{path}: expected 17 or 18 space-separated columns, found {sorted(n_cols)}")
    try:
        num = np.array([[float(v) for i, v in enumerate(r) if i != 2][:16] for r in rows])
        score = np.array([float(r[17]) if len(r) == 18 else 1.0 for r in rows])
    except ValueError as exc:
        raise KittiFormatError(f"{path}: non-numeric field ({exc})") from exc
    return KittiObjects(
        frame=_frames(num[:, 0], path),
        track_id=num[:, 1].astype(np.int64),
        type=np.array([r[2] for r in rows]),
        truncated=num[:, 2],
        occluded=num[:, 3].astype(int),
        alpha=num[:, 4],
        box2d=num[:, 5:9],
        dims=num[:, 9:12],
        loc=num[:, 12:15],
        rotation_y=num[:, 15],
        score=score,
    )


def format_objects(objs: KittiObjects) -> str:
    """KITTI tracking result text (18 columns), sorted by frame then id."""
    order = np.lexsort((objs.track_id, objs.frame))
    lines = []
    for i in order:
        b, d, t = objs.box2d[i], objs.dims[i], objs.loc[i]
        lines.append(
            f"{objs.frame[i]} {objs.track_id[i]} {objs.type[i]} {objs.truncated[i]:g} {objs.occluded[i]} "
            f"{objs.alpha[i]:.6f} {b[0]:.4f} {b[1]:.4f} {b[2]:.4f} {b[3]:.4f} "
            f"{d[0]:.4f} {d[1]:.4f} {d[2]:.4f} {t[0]:.4f} {t[1]:.4f} {t[2]:.4f} "
            f"{objs.rotation_y[i]:.6f} {objs.score[i]:.6f}"
        )
    return "\n".join(lines) + ("\n" if lines else "")


def write_objects(path: str | Path, objs: KittiObjects) -> None:
    """Write a KITTI tracking result file atomically."""
    atomic_write_text(path, format_objects(objs))


@dataclass
class LidarDetections:
    """PointRCNN 3D detections of one class in one sequence (camera frame)."""

    frame: np.ndarray  # (N,) int64
    type: str
    box2d: np.ndarray  # (N, 4) px
    score: np.ndarray  # (N,)
    dims: np.ndarray  # (N, 3) h, w, l
    loc: np.ndarray  # (N, 3) bottom centre, camera frame
    rotation_y: np.ndarray  # (N,)
    alpha: np.ndarray  # (N,)


@dataclass
class ImageDetections:
    """RRC 2D detections of one class in one sequence."""

    frame: np.ndarray  # (N,) int64
    box2d: np.ndarray  # (N, 4) px
    score: np.ndarray  # (N,)


def _read_csv(path: Path, n_cols: int) -> np.ndarray:
    rows = _read_rows(path, ",")
    if not rows:
        return np.zeros((0, n_cols))
    if {len(r) for r in rows} != {n_cols}:
        raise KittiFormatError(f"{path}: expected {n_cols} comma-separated columns")
    try:
        return np.array(rows, dtype=float)
    except ValueError as exc:
        raise KittiFormatError(f"{path}: non-numeric field ({exc})") from exc


def read_lidar_detections(path: str | Path, type_name: str) -> LidarDetections:
    """PointRCNN file: frame, type id, 2D box (4), score, h w l, x y z, rotation_y, alpha."""
    d = _read_csv(Path(path), 15)
    frames = _frames(d[:, 0], Path(path))
    return LidarDetections(frames, type_name, d[:, 2:6], d[:, 6], d[:, 7:10], d[:, 10:13], d[:, 13], d[:, 14])


def read_image_detections(path: str | Path) -> ImageDetections:
    """RRC file: frame, 2D box (4, px), score."""
    d = _read_csv(Path(path), 6)
    return ImageDetections(_frames(d[:, 0], Path(path)), d[:, 1:5], d[:, 5])


@dataclass
class KittiCalib:
    """The parts of a KITTI tracking calibration the trackers need."""

    P2: np.ndarray  # (3, 4) rectified camera 2 projection, px
    R_rect: np.ndarray  # (3, 3)
    Tr_velo_cam: np.ndarray  # (4, 4) camera (unrectified) from velodyne

    def project_camera(self, xyz_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) of camera-frame points and whether each lies in front of the camera."""
        xyz = np.asarray(xyz_cam, float).reshape(-1, 3)
        uvw = np.hstack([xyz, np.ones((len(xyz), 1))]) @ self.P2.T
        front = uvw[:, 2] > 0.1
        uv = uvw[:, :2] / np.where(front, uvw[:, 2], 1.0)[:, None]
        return uv, front


def read_calib(path: str | Path) -> KittiCalib:
    """KITTI tracking calibration: 'P2:' (or 'P2'), 'R_rect'/'R0_rect', 'Tr_velo_cam'/'Tr_velo_to_cam'."""
    path = Path(path)
    if not path.is_file():
        raise KittiFormatError(f"calibration not found: {path}")
    values: dict[str, np.ndarray] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise KittiFormatError(f"{path}: not a text (UTF-8) calibration file") from exc
    for line in lines:
        parts = line.replace(":", " ").split()
        if len(parts) > 1:
            try:
                values[parts[0]] = np.array(parts[1:], float)
            except ValueError as exc:
                raise KittiFormatError(f"{path}: bad calibration line {parts[0]!r}") from exc

    def get(*names: str, size: int) -> np.ndarray:
        for n in names:
            if n in values and values[n].size == size:
                return values[n]
        raise KittiFormatError(f"{path}: no {names[0]} entry with {size} values")

    P2 = get("P2", size=12).reshape(3, 4)
    tr = np.eye(4)
    tr[:3, :] = get("Tr_velo_cam", "Tr_velo_to_cam", size=12).reshape(3, 4)
    return KittiCalib(P2, get("R_rect", "R0_rect", size=9).reshape(3, 3), tr)


# ---------------------------------------------------------------------------------------
# box conversions


def camera_to_ground(dims: np.ndarray, loc: np.ndarray, rotation_y: np.ndarray) -> np.ndarray:
    """(N, 7) ground-frame boxes (x, y, z, yaw, l, w, h; box centre) from KITTI camera boxes."""
    dims, loc = np.asarray(dims, float).reshape(-1, 3), np.asarray(loc, float).reshape(-1, 3)
    centre = loc - np.column_stack([np.zeros(len(loc)), dims[:, 0] / 2, np.zeros(len(loc))])
    out = np.zeros((len(loc), 7))
    out[:, :3] = centre @ R_GROUND_CAM.T
    out[:, 3] = wrap_angle(-np.asarray(rotation_y, float) - np.pi / 2)
    out[:, 4], out[:, 5], out[:, 6] = dims[:, 2], dims[:, 1], dims[:, 0]
    return out


def ground_to_camera(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """KITTI (dims h w l, bottom-centre location, rotation_y) from ground-frame boxes."""
    boxes = np.asarray(boxes, float).reshape(-1, 7)
    centre = boxes[:, :3] @ R_GROUND_CAM  # inverse of a rotation is its transpose
    dims = np.column_stack([boxes[:, 6], boxes[:, 5], boxes[:, 4]])
    loc = centre + np.column_stack([np.zeros(len(boxes)), dims[:, 0] / 2, np.zeros(len(boxes))])
    return dims, loc, wrap_angle(-boxes[:, 3] - np.pi / 2)


# ---------------------------------------------------------------------------------------
# data folders


def find_sequences(data_dir: str | Path) -> list[str]:
    """Sequence names (SSSS) that have a calibration file in ``data_dir``/calib."""
    calib = Path(data_dir) / "calib"
    if not calib.is_dir():
        raise KittiFormatError(f"{data_dir}: no calib/ folder (expected the KITTI tracking layout)")
    return sorted(p.stem for p in calib.glob("*.txt"))
