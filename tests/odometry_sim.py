"""One short simulated recording shared by the odometry and pipeline tests (simulated once
per test process): the demo rig with a 32-beam lidar on a small world, 8 s, no camera."""

from __future__ import annotations

from pathlib import Path

from sim_helpers import tiny_scenario

from rugslam.sim.record import record

DURATION_S = 8.0
_CACHE: dict[str, Path] = {}


def small_recording(tmp_path_factory) -> Path:
    """Folder with bag/ and ground_truth/ (see rugslam.sim.record)."""
    if "out" not in _CACHE:
        out = tmp_path_factory.mktemp("odometry_sim")
        scenario = tiny_scenario(seed=5, duration_s=DURATION_S, camera=False, beams=32, columns=900)
        record(scenario, out, progress=False)
        _CACHE["out"] = out
    return _CACHE["out"]
