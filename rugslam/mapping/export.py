"""Write a point-cloud map as PCD (open3d), atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rugslam._open3d import o3d
from rugslam.errors import RugslamError
from rugslam.io.files import atomic_path


class MapExportError(RugslamError):
    """A map that cannot be written."""


def write_pcd(path: str | Path, points: np.ndarray) -> None:
    """Write (N, 3) points (m) to ``path`` as a binary PCD; a reader never sees half a file."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    with atomic_path(path) as tmp:
        # the temporary keeps the target's name, so open3d picks the format from the suffix
        if not o3d.io.write_point_cloud(str(tmp), cloud, write_ascii=False, compressed=False):
            raise MapExportError(f"could not write the map to {path}")


def read_pcd(path: str | Path) -> np.ndarray:
    """(N, 3) points of a PCD/PLY file."""
    if not Path(path).is_file():
        raise MapExportError(f"no such map file: {path}")
    return np.asarray(o3d.io.read_point_cloud(str(path)).points)
