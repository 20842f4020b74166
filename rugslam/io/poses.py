"""Trajectory files in the formats other tools read: TUM and KITTI.

- TUM (RGB-D benchmark): one pose a line, ``timestamp tx ty tz qx qy qz qw``, timestamp in float
  seconds, quaternion Hamilton with w last; ``#`` starts a comment.
- KITTI (odometry benchmark): one pose a line, the first three rows of the 4x4 matrix,
  row-major, 12 numbers; no timestamps (frames are matched by index).

Both hold ``T_parent_child`` (the child frame's pose in the parent). In the library a
trajectory is a :class:`rugslam.types.Trajectory` (int64 ns stamps, (N, 4, 4) poses); KITTI
files carry no time, so reading one yields stamps 0, 1, 2, ... ns (frame indices).
"""

from __future__ import annotations

from decimal import ROUND_HALF_EVEN, Decimal
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from rugslam.errors import RugslamError
from rugslam.io.files import atomic_write_text
from rugslam.types import NS_PER_S, Trajectory

FORMATS = ("tum", "kitti")


class PoseFileError(RugslamError):
    """A pose file is missing or malformed."""


def _rows(path: Path, width: int, what: str) -> tuple[np.ndarray, list[str]]:
    """Numeric rows of a whitespace (or comma) separated file, skipping blanks and # comments,
    and the first field of each row as written (for exact timestamps)."""
    if not path.is_file():
        raise PoseFileError(f"pose file not found: {path}")
    rows: list[list[float]] = []
    firsts: list[str] = []
    try:
        text_lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise PoseFileError(f"{path}: not a text (UTF-8) pose file") from exc
    for number, line in enumerate(text_lines, start=1):
        text = line.split("#", 1)[0].replace(",", " ").strip()
        if not text:
            continue
        fields = text.split()
        if len(fields) != width:
            raise PoseFileError(
                f"{path}:{number}: expected {width} numbers a line ({what}), got {len(fields)}"
            )
        try:
            rows.append([float(f) for f in fields])
            firsts.append(fields[0])
        except ValueError as exc:
            raise PoseFileError(f"{path}:{number}: not a number ({exc})") from exc
    if not rows:
        raise PoseFileError(f"{path}: no poses")
    data = np.asarray(rows, dtype=np.float64)
    if not np.all(np.isfinite(data)):
        raise PoseFileError(f"{path}: contains NaN or infinite values")
    return data, firsts


def _stamp_ns(text: str) -> int:
    """Decimal seconds to integer nanoseconds exactly (a float64 loses ~1e-7 s at epoch times)."""
    return int((Decimal(text) * NS_PER_S).to_integral_value(ROUND_HALF_EVEN))


def _poses_from(rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    poses = np.tile(np.eye(4), (len(translations), 1, 1))
    poses[:, :3, :3] = rotations
    poses[:, :3, 3] = translations
    return poses


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM file; quaternions are normalised (files carry rounded values)."""
    path = Path(path)
    data, stamps = _rows(path, 8, "timestamp tx ty tz qx qy qz qw")
    quats = data[:, 4:8]
    norms = np.linalg.norm(quats, axis=1)
    if np.any(norms < 1e-6):
        raise PoseFileError(f"{path}: zero-length quaternion")
    rotations = Rotation.from_quat(quats / norms[:, None]).as_matrix()  # scipy order: x y z w
    stamps_ns = np.array([_stamp_ns(text) for text in stamps], dtype=np.int64)
    return Trajectory(stamps_ns, _poses_from(rotations, data[:, 1:4]))


def read_kitti(path: str | Path) -> Trajectory:
    """Read a KITTI file; stamps are the frame indices (0, 1, 2, ... ns)."""
    data, _ = _rows(Path(path), 12, "3x4 pose, row-major")
    poses = np.tile(np.eye(4), (len(data), 1, 1))
    poses[:, :3, :] = data.reshape(-1, 3, 4)
    return Trajectory(np.arange(len(data), dtype=np.int64), poses)


def read_poses(path: str | Path, fmt: str) -> Trajectory:
    """Read a trajectory in ``fmt`` ('tum' or 'kitti')."""
    if fmt == "tum":
        return read_tum(path)
    if fmt == "kitti":
        return read_kitti(path)
    raise PoseFileError(f"unknown pose format {fmt!r} (expected one of {', '.join(FORMATS)})")


def _format_stamp(stamp_ns: int) -> str:
    """Integer nanoseconds as exact decimal seconds (float seconds would round at 1e-7 s)."""
    sign = "-" if stamp_ns < 0 else ""
    seconds, nanos = divmod(abs(stamp_ns), NS_PER_S)
    return f"{sign}{seconds}.{nanos:09d}"


def format_tum(trajectory: Trajectory) -> str:
    """TUM text: stamps with nanosecond precision, quaternions with w last."""
    quats = Rotation.from_matrix(trajectory.poses[:, :3, :3]).as_quat()
    lines = [
        _format_stamp(int(ns)) + " " + " ".join(f"{v:.9f}" for v in (*T[:3, 3], *q))
        for ns, T, q in zip(trajectory.stamps_ns, trajectory.poses, quats, strict=True)
    ]
    return "# timestamp tx ty tz qx qy qz qw\n" + "\n".join(lines) + "\n"


def format_kitti(trajectory: Trajectory) -> str:
    """KITTI text: 12 numbers a line (the top 3x4 block, row-major)."""
    return "".join(" ".join(f"{v:.9e}" for v in T[:3, :].ravel()) + "\n" for T in trajectory.poses)


def write_tum(path: str | Path, trajectory: Trajectory) -> None:
    """Write a TUM file atomically."""
    atomic_write_text(path, format_tum(trajectory))


def write_kitti(path: str | Path, trajectory: Trajectory) -> None:
    """Write a KITTI file atomically (stamps are dropped: the format has none)."""
    atomic_write_text(path, format_kitti(trajectory))
