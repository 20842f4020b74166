"""Actors' true trajectories as ``frame id x y z`` text files, without simulating the sensors.

The trajectory-prediction benchmark needs only where the actors are, not what the lidar or
the camera saw, so this samples :meth:`Actors.boxes` at the sweep start times a recording
would use (frame k at k / lidar rate, e.g. 10 Hz) and skips all ray casting. The rows are the
box centres ``objects.csv`` holds for the same scenario (same frames, ids and centres).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.io.files import atomic_write_text
from rugslam.sim.scenario import Scenario
from rugslam.sim.simulator import Simulation, build


@dataclass
class ActorTrajectories:
    """Every actor's box centre at every sweep start of a run."""

    frames: np.ndarray  # (T,) int64 sweep indices
    ids: np.ndarray  # (M,) int64 actor instance ids
    centres: np.ndarray  # (T, M, 3) float64 box centres in map, metres
    hz: float  # sweep rate, frames per second

    def format(self) -> str:
        """``frame id x y z`` lines, frame-major (as real trajectory files interleave tracks)."""
        lines = [
            f"{frame} {actor} {x:.6f} {y:.6f} {z:.6f}"
            for frame, row in zip(self.frames, self.centres, strict=True)
            for actor, (x, y, z) in zip(self.ids, row, strict=True)
        ]
        return "\n".join(lines) + "\n"


def actor_trajectories(sim: Simulation) -> ActorTrajectories:
    """Box centres of ``sim``'s actors at each of its sweep start times."""
    frames = np.arange(sim.n_sweeps, dtype=np.int64)
    times_s = np.array([sim.sweep_start_s(int(k)) for k in frames])
    centres, _ = sim.actors.boxes(times_s)
    ids = np.array([a.instance for a in sim.actors.actors], np.int64)
    return ActorTrajectories(frames, ids, centres, sim.scenario.sensors.lidar.rate_hz)


def write_trajectories(scenario: Scenario, path: str | Path, duration_s: float | None = None) -> Path:
    """Write the actors' trajectories of ``scenario`` (its duration, or ``duration_s``) to ``path``."""
    path = Path(path)
    atomic_write_text(path, actor_trajectories(build(scenario, duration_s)).format())
    return path
