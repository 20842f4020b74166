"""KITTI Velodyne scans (``NNNNNN.bin``: float32 x y z reflectance) as a bag `rugslam map` reads.

KITTI's odometry and raw scans carry no per-point time and no IMU; written at the scanner's
10 Hz, stamped 0.1 s apart, they make a lidar-only recording like many users' bags.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError
from rugslam.io.bag_writer import BagWriter
from rugslam.types import NS_PER_S, Sweep

KITTI_PERIOD_S = 0.1


def read_kitti_scan(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float64 points (m) and (N,) float32 reflectance of one ``.bin`` scan."""
    data = np.fromfile(path, np.float32)
    if data.size % 4:
        raise RugslamError(f"{path}: not a KITTI scan (float32 x y z reflectance)")
    data = data.reshape(-1, 4)
    return data[:, :3].astype(np.float64), data[:, 3].copy()


def write_scans_bag(scans: list[Path], bag: str | Path, topic: str = "/velodyne_points") -> None:
    """A bag with one PointCloud2 per scan, 0.1 s apart, frame ``lidar``, no time field."""
    if not scans:
        raise RugslamError("no KITTI scans given")
    with BagWriter(bag) as out:
        for k, path in enumerate(scans):
            xyz, reflectance = read_kitti_scan(path)
            stamp = NS_PER_S + int(round(k * KITTI_PERIOD_S * NS_PER_S))
            out.write_sweep(topic, Sweep(stamp, xyz, time=None, intensity=reflectance))
