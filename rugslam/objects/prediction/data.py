"""Trajectory files, fixed-length windows and the normalisation the literature uses.

A trajectory file has one observation a line, ``frame id x y [z]``, whitespace separated
(2D or 3D, metres). The frame step (e.g. 10 in ETH/UCY, 1 in the simulator's ground truth) is
read from the file itself: it is the most common gap between consecutive observations of a
track. A window is a run of ``past + future`` consecutive frames of one track (stride 1); a
missing frame breaks a run.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError


class TrajectoryDataError(RugslamError):
    """A trajectory file or folder is missing, malformed, or yields no windows."""


@dataclass
class TrackFile:
    """Every observation of one trajectory file, sorted by (track id, frame)."""

    frames: np.ndarray  # (N,) int64 frame numbers
    ids: np.ndarray  # (N,) int64 track ids
    xyz: np.ndarray  # (N, D) float64 positions, metres, D = 2 or 3
    frame_step: int  # frame-number increment between consecutive observations
    source: str

    @property
    def dim(self) -> int:
        return int(self.xyz.shape[1])


@dataclass
class Windows:
    """Fixed-length (past, future) windows, one row per window."""

    past: np.ndarray  # (N, P, D) float64, metres
    future: np.ndarray  # (N, F, D) float64, metres
    track_id: np.ndarray  # (N,) int64
    frame: np.ndarray  # (N,) int64, frame number of the last observed (present) point
    source: np.ndarray  # (N,) int64, index into `sources`
    sources: list[str]

    def __len__(self) -> int:
        return int(self.past.shape[0])

    @property
    def dim(self) -> int:
        return int(self.past.shape[2])

    def subset(self, index: np.ndarray) -> Windows:
        return Windows(
            self.past[index],
            self.future[index],
            self.track_id[index],
            self.frame[index],
            self.source[index],
            self.sources,
        )


def read_track_file(path: str | Path) -> TrackFile:
    """Read a ``frame id x y [z]`` file; raises TrajectoryDataError on anything malformed."""
    path = Path(path)
    if not path.is_file():
        raise TrajectoryDataError(f"trajectory file not found: {path}")
    try:
        table = np.loadtxt(path, dtype=np.float64, ndmin=2, comments="#")
    except ValueError as exc:
        raise TrajectoryDataError(f"{path}: not a 'frame id x y [z]' table ({exc})") from exc
    if table.shape[0] == 0:
        raise TrajectoryDataError(f"{path}: no observations")
    if table.shape[1] not in (4, 5):
        raise TrajectoryDataError(f"{path}: expected 4 or 5 columns (frame id x y [z]), got {table.shape[1]}")
    if not np.all(np.isfinite(table)):
        raise TrajectoryDataError(f"{path}: contains NaN or infinite values")
    frames = np.round(table[:, 0]).astype(np.int64)
    ids = np.round(table[:, 1]).astype(np.int64)
    order = np.lexsort((frames, ids))
    frames, ids, xyz = frames[order], ids[order], table[order, 2:]
    same_track = ids[1:] == ids[:-1]
    gaps = np.diff(frames)[same_track]
    if np.any(gaps == 0):
        row = int(np.flatnonzero(same_track & (np.diff(frames) == 0))[0])
        raise TrajectoryDataError(f"{path}: track {ids[row]} has two observations at frame {frames[row]}")
    return TrackFile(frames, ids, xyz, _frame_step(gaps, frames, path), str(path))


def _frame_step(gaps: np.ndarray, frames: np.ndarray, path: Path) -> int:
    """The most common within-track gap (ties: the smallest); else the file's smallest gap."""
    if gaps.size == 0:
        gaps = np.diff(np.unique(frames))
    if gaps.size == 0:
        raise TrajectoryDataError(f"{path}: a single frame, so no frame step can be read")
    values, counts = np.unique(gaps, return_counts=True)
    return int(values[np.argmax(counts)])


def trajectory_files(paths: Iterable[str | Path]) -> list[Path]:
    """Expand folders into their ``*.txt`` files (recursively, sorted); files pass as given."""
    found: list[Path] = []
    for item in map(Path, paths):
        if item.is_dir():
            files = sorted(p for p in item.rglob("*.txt") if p.is_file())
            if not files:
                raise TrajectoryDataError(f"{item}: folder holds no .txt trajectory files")
            found.extend(files)
        elif item.is_file():
            found.append(item)
        else:
            raise TrajectoryDataError(f"no such file or folder: {item}")
    if not found:
        raise TrajectoryDataError("no trajectory files given")
    return found


def track_windows(tracks: TrackFile, past: int, future: int, source: int = 0) -> Windows:
    """Every window of ``past + future`` consecutive frames (stride 1) in one file."""
    if past < 1 or future < 1:
        raise TrajectoryDataError(f"past and future must be at least 1 step, got {past} and {future}")
    length = past + future
    # A run breaks where the track changes or a frame is skipped.
    breaks = (tracks.ids[1:] != tracks.ids[:-1]) | (np.diff(tracks.frames) != tracks.frame_step)
    starts = np.concatenate([[0], np.flatnonzero(breaks) + 1])
    ends = np.concatenate([starts[1:], [len(tracks.frames)]])
    first = [np.arange(s, e - length + 1) for s, e in zip(starts, ends, strict=True) if e - s >= length]
    first_idx = np.concatenate(first) if first else np.zeros(0, np.int64)
    rows = first_idx[:, None] + np.arange(length)[None, :]
    seq = tracks.xyz[rows].reshape(len(first_idx), length, tracks.dim)
    present = first_idx + past - 1
    return Windows(
        seq[:, :past].copy(),
        seq[:, past:].copy(),
        tracks.ids[present],
        tracks.frames[present],
        np.full(len(first_idx), source, np.int64),
        [tracks.source],
    )


def load_windows(paths: Sequence[str | Path], past: int, future: int) -> Windows:
    """Windows of every trajectory file under ``paths``, concatenated in file order.

    All files must share one dimension (2D or 3D); a set with no window is an error.
    """
    files = trajectory_files(paths)
    parts = [track_windows(read_track_file(f), past, future, i) for i, f in enumerate(files)]
    dims = {p.dim for p in parts}
    if len(dims) > 1:
        raise TrajectoryDataError(f"files mix 2D and 3D trajectories ({sorted(dims)})")
    windows = Windows(
        np.concatenate([p.past for p in parts]),
        np.concatenate([p.future for p in parts]),
        np.concatenate([p.track_id for p in parts]),
        np.concatenate([p.frame for p in parts]),
        np.concatenate([p.source for p in parts]),
        [str(f) for f in files],
    )
    if len(windows) == 0:
        raise TrajectoryDataError(
            f"no track in {len(files)} file(s) has {past + future} consecutive frames "
            f"(past {past} + future {future})"
        )
    return windows


# ---------------------------------------------------------------------------------------
# normalisation


@dataclass
class Normalizer:
    """Per-window rigid transform: present point to the origin, heading along +x.

    The rotation acts on x and y only (about +z), so 3D trajectories keep their height
    differences. ``forward`` maps metres in the world to the canonical frame, ``inverse`` back.
    """

    origin: np.ndarray  # (N, D) the last observed point, metres
    rotation: np.ndarray  # (N, 2, 2) world xy -> canonical xy

    def forward(self, x: np.ndarray) -> np.ndarray:
        """(N, ..., D) world points to the canonical frame."""
        return self._apply(x - self._expand(self.origin, x.ndim), self.rotation)

    def inverse(self, y: np.ndarray) -> np.ndarray:
        """(N, ..., D) canonical points back to the world."""
        return self._apply(y, np.swapaxes(self.rotation, 1, 2)) + self._expand(self.origin, y.ndim)

    @staticmethod
    def _expand(a: np.ndarray, ndim: int) -> np.ndarray:
        return a.reshape(a.shape[0], *([1] * (ndim - 2)), a.shape[1])

    @staticmethod
    def _apply(x: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        out = x.copy()
        flat = x[..., :2].reshape(x.shape[0], -1, 2)
        out[..., :2] = np.einsum("nij,nkj->nki", rotation, flat).reshape(x[..., :2].shape)
        return out


def normalizer_for(past: np.ndarray, rotate: bool = True, min_motion_m: float = 1e-3) -> Normalizer:
    """The normaliser of (N, P, D) histories.

    With ``rotate``, the heading is the direction of the whole observed displacement (less
    noisy than the last step); a track that moved less than ``min_motion_m`` keeps its axes.
    """
    n = past.shape[0]
    rotation = np.tile(np.eye(2), (n, 1, 1))
    if rotate:
        d = past[:, -1, :2] - past[:, 0, :2]
        norm = np.linalg.norm(d, axis=1)
        moving = norm > min_motion_m
        c = np.where(moving, d[:, 0] / np.maximum(norm, 1e-12), 1.0)
        s = np.where(moving, d[:, 1] / np.maximum(norm, 1e-12), 0.0)
        rotation = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], 1)
    return Normalizer(past[:, -1].copy(), rotation)
