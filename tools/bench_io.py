"""Throughput of bag writing, reading and frame assembly on a lidar-sized recording.

    python tools/bench_io.py [--sweeps 100] [--points 131072] [--format mcap]

Writes 10 Hz sweeps of ``--points`` points (x y z intensity ring time) with 200 Hz IMU into
a temporary bag, then times reading it back through iter_frames.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from rugslam.io.bag_reader import open_bag
from rugslam.io.bag_writer import BagWriter
from rugslam.io.frames import iter_frames
from rugslam.types import ImuSamples, Sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweeps", type=int, default=100)
    parser.add_argument("--points", type=int, default=128 * 1024)
    parser.add_argument("--format", choices=["mcap", "sqlite3", "ros1"], default="mcap")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    n = args.points
    template = Sweep(
        0,
        rng.normal(size=(n, 3)) * 20,
        time=np.linspace(0, 0.1, n, dtype=np.float32),
        intensity=rng.uniform(0, 255, n).astype(np.float32),
        ring=(np.arange(n) % 128).astype(np.uint16),
    )
    t0 = 10**18
    imu_stamps = t0 + np.arange(args.sweeps * 20, dtype=np.int64) * 5_000_000
    imu = ImuSamples(imu_stamps, rng.normal(size=(len(imu_stamps), 3)), rng.normal(size=(len(imu_stamps), 3)))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / ("bench.bag" if args.format == "ros1" else "bench")
        start = time.perf_counter()
        with BagWriter(path, args.format) as bag:
            bag.write_imu("/imu", imu)
            for k in range(args.sweeps):
                template.stamp_ns = t0 + k * 100_000_000
                bag.write_sweep("/points", template)
        write_s = time.perf_counter() - start
        size_mb = sum(p.stat().st_size for p in ([path] if path.is_file() else path.iterdir())) / 1e6
        start = time.perf_counter()
        with open_bag(path) as bag:
            frames = sum(1 for _ in iter_frames(bag, "/points", "/imu"))
        read_s = time.perf_counter() - start
    print(f"{args.format}: {args.sweeps} sweeps x {n} points, {size_mb:.0f} MB")
    print(f"write  {write_s:.2f} s  ({args.sweeps / write_s:.1f} sweeps/s, {size_mb / write_s:.0f} MB/s)")
    print(f"frames {read_s:.2f} s  ({frames / read_s:.1f} frames/s, {size_mb / read_s:.0f} MB/s)")


if __name__ == "__main__":
    main()
