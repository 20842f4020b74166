"""Benchmark the simulator: simulated sweeps per second, camera on, bag and ground truth written.

    python tools/bench_sim.py [SCENARIO] [--sweeps N] [--no-camera]

Runs ``rugslam.sim.record.record`` for N sweeps of SCENARIO (default sim00, 30 sweeps) into
a temporary folder and prints the world-building time and the sweeps per second of the
recording loop (lidar cast, camera render, IMU, labels, boxes, bag and ground-truth writes),
and the CPU seconds per sweep (world building included; every thread of the process), which
varies much less than wall time on a shared machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from rugslam.sim.record import record
from rugslam.sim.scenario import Scenario, load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="sim00", help="scenario name or YAML file")
    parser.add_argument("--sweeps", type=int, default=30, help="sweeps to simulate (default 30)")
    parser.add_argument("--no-camera", action="store_true", help="turn the camera off")
    args = parser.parse_args()

    scenario = load_scenario(args.scenario)
    if args.no_camera:
        data = scenario.model_dump()
        data["sensors"]["camera"]["enabled"] = False
        scenario = Scenario.model_validate(data)
    duration = args.sweeps / scenario.sensors.lidar.rate_hz
    with tempfile.TemporaryDirectory() as tmp:
        cpu_s = time.process_time()
        summary = record(scenario, tmp, duration_s=duration, progress=False)
        cpu_s = time.process_time() - cpu_s
    camera = "off" if args.no_camera else f"{scenario.sensors.camera.width}x{scenario.sensors.camera.height}"
    print(summary.format())
    print(
        f"bench_sim: {scenario.name}, {summary.sweeps} sweeps, camera {camera}, {os.cpu_count()} CPUs: "
        f"{summary.sweeps_per_s:.2f} sweeps/s (world built in {summary.build_s:.1f} s), "
        f"{cpu_s / max(summary.sweeps, 1):.3f} CPU s/sweep (world building included)"
    )


if __name__ == "__main__":
    main()
