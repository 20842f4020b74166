"""A simulator recording's lidar sweeps with their per-point labels, for training and benchmarks.

``OUT/bag`` holds the sweeps (``/lidar/points``, in the lidar frame, header stamp = sweep
start) and ``OUT/ground_truth/labels/NNNNNN.label`` one uint32 per point in the same order
(class in the low 16 bits, instance in the high 16).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError


@dataclass
class LabelledSweep:
    """One sweep in the lidar frame and its point labels."""

    index: int  # 0-based sweep index in the bag
    stamp_ns: int  # sweep start
    xyz: np.ndarray  # (N, 3) m, lidar frame, as recorded (not deskewed)
    semantic: np.ndarray  # (N,) int64 SemanticClass
    instance: np.ndarray  # (N,) int64 actor id, 0 = static


def iter_labelled_sweeps(recording: str | Path, every: int = 1) -> Iterator[LabelledSweep]:
    """Every ``every``-th sweep of a recording folder (``bag/`` and ``ground_truth/``) with labels."""
    from rugslam.objects.detection.detect_bag import iter_bag_sweeps
    from rugslam.sim.groundtruth import decode_labels, read_labels

    recording = Path(recording)
    labels_dir = recording / "ground_truth" / "labels"
    for index, sweep in enumerate(iter_bag_sweeps(recording / "bag")):
        if index % every:
            continue
        path = labels_dir / f"{index:06d}.label"
        if not path.is_file():
            raise RugslamError(f"labels not found: {path}")
        semantic, instance = decode_labels(read_labels(path))
        if len(semantic) != len(sweep.xyz):
            raise RugslamError(f"{path}: {len(semantic)} labels for {len(sweep.xyz)} points")
        yield LabelledSweep(index, sweep.stamp_ns, sweep.xyz, semantic, instance)


class RecordingTerrain:
    """The terrain of a recording (rebuilt from its scenario.yaml and seed) and its lidar poses.

    ``truth(index, xyz)`` gives, per lidar-frame point of sweep ``index``, its height above the
    terrain (m, along map z) and the terrain slope under it (deg): the benchmark's truth for
    ground points on slopes.
    """

    def __init__(self, recording: str | Path) -> None:
        from rugslam.io.poses import read_tum
        from rugslam.sim.scenario import load_scenario
        from rugslam.sim.simulator import stream
        from rugslam.sim.terrain import Terrain

        gt = Path(recording) / "ground_truth"
        scenario = load_scenario(gt / "scenario.yaml")
        self.terrain = Terrain(scenario.terrain, stream(scenario.seed, "terrain"))
        self.T_map_lidar = read_tum(gt / "lidar_poses_tum.txt").poses
        c, Z = self.terrain.grid_heights
        self._c = c
        gy, gx = np.gradient(Z, c, c)  # Z is indexed [iy, ix]
        self._slope_deg = np.degrees(np.arctan(np.hypot(gx, gy)))

    def truth(self, index: int, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T = self.T_map_lidar[index]
        p = xyz @ T[:3, :3].T + T[:3, 3]
        height = p[:, 2] - self.terrain.surface_height(p[:, 0], p[:, 1])
        step = self._c[1] - self._c[0]
        i = np.clip(np.round((p[:, 0] - self._c[0]) / step).astype(np.int64), 0, len(self._c) - 1)
        j = np.clip(np.round((p[:, 1] - self._c[0]) / step).astype(np.int64), 0, len(self._c) - 1)
        return height, self._slope_deg[j, i]
