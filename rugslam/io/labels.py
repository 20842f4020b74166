"""SemanticKITTI ``.label`` files: one little-endian uint32 per point, in the cloud's order.

rugslam writes, per input sweep N (0-based, bag order), ``labels/NNNNNN.label`` with
SemanticKITTI's moving-object convention (what LiDAR-MOS tools read): 9 static (kept in the
map), 251 moving (removed), 0 unused (invalid, out of range, not processed). The simulator's
ground truth uses the same file format with class | instance << 16 values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError
from rugslam.io.files import atomic_write_bytes

UNUSED = 0
STATIC = 9
MOVING = 251


class LabelFileError(RugslamError):
    """A label file that is missing or does not fit its cloud."""


def label_path(folder: str | Path, index: int) -> Path:
    """``folder/NNNNNN.label`` of sweep ``index``."""
    return Path(folder) / f"{int(index):06d}.label"


def moving_labels(dynamic: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """uint32 labels (N,) from a dynamic mask (N,): 251 dynamic, 9 static, 0 where not ``valid``."""
    dynamic = np.asarray(dynamic, bool)
    out = np.where(dynamic, MOVING, STATIC).astype(np.uint32)
    if valid is not None:
        out[~np.asarray(valid, bool)] = UNUSED
    return out


def write_labels(path: str | Path, labels: np.ndarray) -> None:
    """Write uint32 labels (N,) atomically (a reader never sees half a file)."""
    atomic_write_bytes(path, np.asarray(labels, dtype="<u4").tobytes())


def read_labels(path: str | Path, expected: int | None = None) -> np.ndarray:
    """uint32 labels of a ``.label`` file; ``expected`` points checks its length (one line on error)."""
    path = Path(path)
    if not path.is_file():
        raise LabelFileError(f"label file not found: {path}")
    size = path.stat().st_size
    if size % 4:
        raise LabelFileError(f"{path}: {size} bytes is not a whole number of uint32 labels")
    labels = np.fromfile(path, dtype="<u4")
    if expected is not None and len(labels) != expected:
        raise LabelFileError(f"{path}: {len(labels)} labels for a cloud of {expected} points")
    return labels.astype(np.uint32)
