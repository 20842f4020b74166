"""Write the simulator actors' true trajectories as ``frame id x y z`` files, one per scenario.

    python tools/sim_trajectories.py [SCENARIO ...] [-o out/sim_trajectories] [--duration S]

Builds each scenario (default sim00..sim07) and samples its actors' box centres at the sweep
rate (10 Hz) over the scenario's duration, with no sensor simulation: the centres
``objects.csv`` of a full ``rugslam sim`` run would hold, in seconds instead of an hour. The
files feed ``rugslam predict train|eval`` and ``tools/bench_prediction.py sim``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rugslam.sim.scenario import load_scenario
from rugslam.sim.trajectories import write_trajectories

SCENARIOS = [f"sim{i:02d}" for i in range(8)]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("scenarios", nargs="*", default=SCENARIOS, help="scenario names or YAML files")
    parser.add_argument("-o", "--out", type=Path, default=Path("out/sim_trajectories"), help="output folder")
    parser.add_argument("--duration", type=float, default=None, help="s to sample (default: scenario's)")
    args = parser.parse_args()
    for name in args.scenarios:
        start = time.perf_counter()
        scenario = load_scenario(name)
        path = write_trajectories(scenario, args.out / f"{scenario.name}.txt", args.duration)
        print(f"{path} ({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
