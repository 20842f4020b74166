"""Clean a few real scans (KITTI .bin, no IMU, no labels): does the cleaning keep the street?

The scans of ../shared/data/kitti_scans are a car driving past parked cars: almost all static.
They are registered scan to scan (GICP, rugslam.slam.registration) and fed to the
:class:`StaticMapper` with no tracks, so only the residual + free-space test can remove
anything; what it removes from walls, parked cars and road is what it would wrongly eat.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rugslam.config import MappingConfig, SlamConfig
from rugslam.mapping.removal import StaticMapper

PERIOD_NS = 100_000_000  # 10 Hz


def read_bin(path: str | Path) -> np.ndarray:
    """(N, 4) float32 x y z intensity of a KITTI velodyne .bin."""
    return np.fromfile(path, np.float32).reshape(-1, 4)


def chain_poses(scans: list[np.ndarray], forward_m: float = 0.7) -> list[np.ndarray]:
    """T_map_lidar of each scan (the first is the map), by scan-to-scan GICP."""
    from rugslam.slam.registration import RegistrationSettings, Target, register

    settings = RegistrationSettings.from_config(SlamConfig())
    poses, guess = [np.eye(4)], np.eye(4)
    guess[0, 3] = forward_m
    for prev, cur in zip(scans[:-1], scans[1:], strict=True):
        reg = register(
            cur[:, :3].astype(np.float64), Target(prev[:, :3].astype(np.float64), settings), guess, 2.0
        )
        poses.append(poses[-1] @ reg.T_target_source)
        guess = reg.T_target_source
    return poses


def clean_scans(
    folder: str | Path, cfg: MappingConfig | None = None, min_range_m: float = 2.5, count: int | None = None
) -> tuple[list[np.ndarray], list[np.ndarray], StaticMapper]:
    """Points in ``map`` per scan, their dynamic masks, and the mapper (residual test only), for
    the first ``count`` scans (default all). Points nearer than ``min_range_m`` (the car
    itself) are invalid (label 0)."""
    files = sorted(Path(folder).glob("*.bin"))[:count]
    scans = [read_bin(f) for f in files]
    poses = chain_poses(scans)
    mapper = StaticMapper(cfg or MappingConfig(), 0.2)
    clouds, labels = [], {}
    for k, (scan, T) in enumerate(zip(scans, poses, strict=True)):
        pts = scan[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        valid = np.linalg.norm(scan[:, :3], axis=1) >= min_range_m
        times = np.full(len(pts), k * PERIOD_NS, np.int64)
        for i, lab in mapper.add_sweep(k, pts, times, valid, (), T, scan[:, 3]):
            labels[i] = lab
        clouds.append(pts)
    for i, lab in mapper.finish():
        labels[i] = lab
    return clouds, [labels[k] == 251 for k in range(len(scans))], mapper
