"""Write a point-cloud map as PCD, atomically; read PCD/PLY maps back."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rugslam._open3d import o3d
from rugslam.errors import RugslamError
from rugslam.io.files import atomic_path, atomic_write_bytes


class MapExportError(RugslamError):
    """A map that cannot be written."""


def pcd_bytes(points: np.ndarray, intensity: np.ndarray | None = None) -> bytes:
    """A binary PCD (v0.7) of (N, 3) points (m, float32) and optionally an intensity field (N,)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    fields = ["x", "y", "z"] + ([] if intensity is None else ["intensity"])
    data = np.empty((len(points), len(fields)), "<f4")
    data[:, :3] = points
    if intensity is not None:
        data[:, 3] = np.asarray(intensity, np.float64).reshape(-1)
    k = len(fields)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(fields)}\nSIZE {' '.join(['4'] * k)}\nTYPE {' '.join(['F'] * k)}\n"
        f"COUNT {' '.join(['1'] * k)}\nWIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {len(points)}\nDATA binary\n"
    )
    return header.encode("ascii") + data.tobytes()


def write_pcd(path: str | Path, points: np.ndarray, intensity: np.ndarray | None = None) -> None:
    """Write (N, 3) points (m) to ``path`` as a binary PCD; a reader never sees half a file.

    With ``intensity`` (N,), or for an empty map, the PCD is written directly (x y z
    [intensity] float32); otherwise by open3d as before.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if intensity is not None or len(points) == 0:
        atomic_write_bytes(path, pcd_bytes(points, intensity))
        return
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
