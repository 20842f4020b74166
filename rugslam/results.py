"""A finished run, to query: poses at any time, the sweeps' records, the map.

What :meth:`rugslam.pipeline.Pipeline.results` returns (and :func:`rugslam.pipeline.run_map`
carries), or :meth:`Results.load` reads back from a run's output folder. Times are int64 ns,
poses 4x4 ``T_map_lidar`` (DESIGN.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rugslam.errors import RugslamError
from rugslam.geometry import interpolate_pose
from rugslam.types import Futures, TrackReport, Trajectory

if TYPE_CHECKING:
    from rugslam.slam.odometry import Odometry, SweepResult


class ResultsError(RugslamError):
    """A folder that is not a run's output, or a query outside the run."""


@dataclass
class Results:
    """The outcome of a run; :meth:`pose_at` answers at any stamp the run covers."""

    trajectory: Trajectory  # T_map_lidar at every sweep start (final, loop-corrected)
    keyframes: Trajectory  # T_map_lidar of the graph's keyframes
    sweeps: list[SweepResult] = field(default_factory=list)  # per sweep, as processed
    loop_closures: int = 0
    raw_map_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (M, 3) m, map
    static_map_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # dynamic removed
    raw_map_intensity: np.ndarray | None = None  # (M,) mean intensity per voxel
    static_map_intensity: np.ndarray | None = None
    tracks: list[TrackReport] = field(default_factory=list)  # per sweep, confirmed tracks in map
    futures: list[Futures] = field(default_factory=list)  # per sweep with tracks, their futures in map
    _odometry: Odometry | None = field(default=None, repr=False)  # IMU-rate poses while in memory

    def __len__(self) -> int:
        return len(self.trajectory)

    @property
    def failed_registrations(self) -> int:
        """Sweeps after the first whose registration failed (the IMU prediction carried them)."""
        return sum(1 for s in self.sweeps[1:] if not s.registered)

    @property
    def recovered_registrations(self) -> int:
        """Sweeps whose first registration failed and another starting guess passed."""
        return sum(1 for s in self.sweeps if s.recovered)

    @property
    def degenerate_registrations(self) -> int:
        """Sweeps whose registration left a translation direction barely constrained."""
        return sum(1 for s in self.sweeps if s.degenerate)

    def raw_map(self) -> np.ndarray:
        """(M, 3) m: every registered point in ``map``, one centroid per export voxel."""
        return self.raw_map_points

    def static_map(self) -> np.ndarray:
        """(M, 3) m: the clean map, dynamic points removed, one centroid per export voxel."""
        return self.static_map_points

    def pose_at(self, stamp_ns: int) -> np.ndarray:
        """4x4 T_map_lidar at ``stamp_ns``: the IMU-rate motion inside a sweep when the run is in
        memory, else interpolated between sweep starts (Slerp / linear)."""
        if self._odometry is not None:
            return self._odometry.pose_at(int(stamp_ns))
        stamps = self.trajectory.stamps_ns
        if len(stamps) == 0 or not stamps[0] <= stamp_ns <= stamps[-1]:
            span = f"[{stamps[0]}, {stamps[-1]}] ns" if len(stamps) else "nothing"
            raise ResultsError(f"no pose at {stamp_ns} ns: the run covers {span}")
        k = min(int(np.searchsorted(stamps, stamp_ns, side="right")) - 1, len(stamps) - 2)
        if k < 0:  # a single sweep
            return self.trajectory.poses[0].copy()
        alpha = (stamp_ns - stamps[k]) / (stamps[k + 1] - stamps[k])
        return interpolate_pose(self.trajectory.poses[k], self.trajectory.poses[k + 1], float(alpha))

    @staticmethod
    def load(output: str | Path) -> Results:
        """The results a `rugslam map` run wrote into ``output`` (poses and map)."""
        from rugslam.io.poses import read_tum
        from rugslam.mapping.export import read_pcd

        out = Path(output)
        poses = out / "poses_tum.txt"
        if not poses.is_file():
            raise ResultsError(f"{out}: not a rugslam map output (no poses_tum.txt)")
        trajectory = read_tum(poses)
        empty = Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4)))
        def cloud(name: str) -> np.ndarray:
            return read_pcd(out / name) if (out / name).is_file() else np.zeros((0, 3))

        return Results(
            trajectory, empty, raw_map_points=cloud("raw_map.pcd"), static_map_points=cloud("static_map.pcd")
        )
