"""Faults injected into a simulated bag: is each survived, or reported, never silently wrong?

    python tools/fault_injection.py [--recording out/faults/demo] [--work out/faults]

The recording (``rugslam sim demo`` unless given) is rewritten with one fault each:
- ``burst``: 30 % of the points of 10 consecutive sweeps dropped;
- ``outage``: 2 s without lidar sweeps;
- ``rotated``: one sweep rotated by 30 degrees about z (a bad message);
- ``imu_stops``: the IMU stops halfway;
- ``empty`` / ``one_range`` / ``nan``: a sweep with 20 points, all points at one range, all NaN.
Each is mapped with the defaults; the table says ATE, failed and recovered registrations, and
whether the run survived (ATE < 0.10 m) or reported its failed sweeps.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rugslam.config import Config
from rugslam.eval.trajectory import evaluate
from rugslam.io.bag_reader import open_bag
from rugslam.io.bag_writer import BagWriter
from rugslam.io.frames import iter_frames
from rugslam.io.poses import read_tum
from rugslam.pipeline import run_map
from rugslam.slam.verification import yaw_turn
from rugslam.types import Frame, Sweep

Fault = Callable[[int, Frame, int], Frame | None]  # (index, frame, sweeps) -> frame, or None to drop


def _drop_points(k: int, f: Frame, n: int) -> Frame:
    if n // 2 <= k < n // 2 + 10:
        keep = np.random.default_rng(k).uniform(size=len(f.sweep)) > 0.3
        s = f.sweep
        f = dataclasses.replace(
            f,
            sweep=Sweep(s.stamp_ns, s.xyz[keep], s.time[keep], s.intensity[keep], s.ring[keep], s.frame_id),
        )
    return f


def _outage(k: int, f: Frame, n: int) -> Frame | None:
    return None if n // 2 <= k < n // 2 + 20 else f


def _rotated(k: int, f: Frame, n: int) -> Frame:
    if k == n // 2:
        R = yaw_turn(np.radians(30.0))[:3, :3]
        f = dataclasses.replace(f, sweep=dataclasses.replace(f.sweep, xyz=f.sweep.xyz @ R.T))
    return f


def _imu_stops(k: int, f: Frame, n: int) -> Frame:
    if k >= n // 2:
        f = dataclasses.replace(f, imu=dataclasses.replace(f.imu, stamps_ns=f.imu.stamps_ns[:0],
                                                             angular_velocity=f.imu.angular_velocity[:0],
                                                             linear_acceleration=f.imu.linear_acceleration[:0]))
    return f


def _bad_sweep(make: Callable[[Sweep], Sweep]) -> Fault:
    def fault(k: int, f: Frame, n: int) -> Frame:
        return dataclasses.replace(f, sweep=make(f.sweep)) if k == n // 2 else f

    return fault


def _few(s: Sweep) -> Sweep:
    return Sweep(s.stamp_ns, s.xyz[:20], s.time[:20], s.intensity[:20], s.ring[:20], s.frame_id)


def _one_range(s: Sweep) -> Sweep:
    return dataclasses.replace(s, xyz=10.0 * s.xyz / np.linalg.norm(s.xyz, axis=1, keepdims=True))


def _nan(s: Sweep) -> Sweep:
    return dataclasses.replace(s, xyz=np.full_like(s.xyz, np.nan))


FAULTS: dict[str, Fault] = {
    "burst": _drop_points,
    "outage": _outage,
    "rotated": _rotated,
    "imu_stops": _imu_stops,
    "empty": _bad_sweep(_few),
    "one_range": _bad_sweep(_one_range),
    "nan": _bad_sweep(_nan),
}


def rewrite(recording: Path, bag: Path, fault: Fault) -> None:
    with open_bag(recording / "bag") as source:
        frames = list(iter_frames(source, "/lidar/points", "/imu/data"))
        transforms = source.static_transforms()
    with BagWriter(bag) as out:
        out.write_tf_static(transforms, 0)
        for k, frame in enumerate(frames):
            keep = frame.imu.stamps_ns >= frame.sweep.stamp_ns if k else slice(None)
            frame = dataclasses.replace(
                frame,
                imu=dataclasses.replace(
                    frame.imu,
                    stamps_ns=frame.imu.stamps_ns[keep],
                    angular_velocity=frame.imu.angular_velocity[keep],
                    linear_acceleration=frame.imu.linear_acceleration[keep],
                ),
            )
            faulty = fault(k, frame, len(frames))
            if faulty is not None:
                out.write_sweep("/lidar/points", faulty.sweep)
            imu = frame.imu if faulty is None else faulty.imu  # a lidar outage keeps the IMU
            if len(imu):
                out.write_imu("/imu/data", imu)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recording", type=Path, default=Path("out/faults/demo"))
    parser.add_argument("--work", type=Path, default=Path("out/faults"))
    parser.add_argument("--faults", nargs="+", default=list(FAULTS), choices=list(FAULTS))
    args = parser.parse_args(argv)
    if not (args.recording / "bag").exists():
        subprocess.run(["rugslam", "sim", "demo", "-o", str(args.recording), "-q"], check=True)
    gt = read_tum(args.recording / "ground_truth" / "lidar_poses_tum.txt")
    print("| fault | sweeps | ATE (m) | failed | recovered | outcome |")
    print("|---|---|---|---|---|---|")
    for name in args.faults:
        bag = args.work / f"{name}_bag"
        if not bag.exists():
            rewrite(args.recording, bag, FAULTS[name])
        run = run_map(bag, args.work / name, Config())
        ate = evaluate(read_tum(args.work / name / "poses_tum.txt"), gt).ate.rmse
        reported = run.failed_registrations or run.warnings
        outcome = "survived" if ate < 0.10 else ("reported" if reported else "SILENT")
        print(
            f"| {name} | {len(run.sweeps)} | {ate:.3f} | {run.failed_registrations} | "
            f"{run.recovered_registrations} | {outcome} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
