"""Benchmark: rugslam's LIO loop against KISS-ICP on the simulated scenarios, side by side.

    python tools/bench_lio.py [--scenarios sim00 sim01 sim02] [--duration S] [--work DIR] [--config FILE]
                              [--no-kiss] [--poses DIR]

Each scenario is simulated into ``--work`` (once; kept for the next run), then its bag is read
once and every frame is given to both estimators, so they see exactly the same sweeps. Reported
per scenario and method: ATE RMSE after SE(3) alignment and RPE per sweep (translation and
rotation RMSE) against the ground-truth lidar poses, and sweeps/s of the estimator alone (bag
decoding is timed separately): per wall second, and per second of the estimator's own CPU time
(``time.thread_time``, which other jobs on a shared machine do not inflate); for rugslam also
the mean milliseconds of each stage (wall).
KISS-ICP (``pip install 'kiss-icp>=1.3'``, a benchmark-only dependency) runs with its default
configuration (voxel size max_range / 100 = 1 m, as its own loader sets it), one thread, the
same range limits as rugslam, deskewing with its constant-velocity model. ``--no-kiss``
leaves it out (rugslam alone, e.g. to compare two configs); ``--poses DIR`` writes rugslam's
poses as ``DIR/<scenario>_tum.txt`` (to check that a change leaves them byte-identical).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rugslam.config import Config, load_config
from rugslam.errors import RugslamError
from rugslam.eval.trajectory import evaluate
from rugslam.io.bag_reader import open_bag
from rugslam.io.poses import read_tum, write_tum
from rugslam.pipeline import Pipeline
from rugslam.slam.odometry import STAGES
from rugslam.threads import single_threaded_blas
from rugslam.types import Trajectory


def simulate(scenario: str, work: Path, duration_s: float | None) -> Path:
    out = work / (scenario if duration_s is None else f"{scenario}_{duration_s:g}s")
    if not (out / "ground_truth" / "lidar_poses_tum.txt").is_file():
        cmd = ["rugslam", "sim", scenario, "-o", str(out), "-q"]
        if duration_s is not None:
            cmd += ["--duration", str(duration_s)]
        subprocess.run(cmd, check=True)
    return out


def kiss_icp(cfg: Config):
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    config = KISSConfig()
    config.data.max_range = cfg.slam.max_range_m
    config.data.min_range = cfg.slam.min_range_m
    config.mapping.voxel_size = config.data.max_range / 100.0
    config.registration.max_num_threads = 1
    return KissICP(config)


def bench(
    recording: Path, cfg: Config, kiss_too: bool = True
) -> tuple[dict[str, dict[str, float]], Trajectory]:
    """Rows per method (see the module doc) and rugslam's trajectory."""
    gt = read_tum(recording / "ground_truth" / "lidar_poses_tum.txt")
    stamps, kiss_poses, stage_ms = [], [], []
    wall = {"rugslam": 0.0, "kiss-icp": 0.0, "decode": 0.0}
    cpu = {"rugslam": 0.0, "kiss-icp": 0.0}  # s of this thread's CPU: others' jobs do not count
    with open_bag(recording / "bag") as bag, single_threaded_blas():  # as rugslam map runs
        pipeline = Pipeline.from_bag(bag, cfg, objects=False)
        odometry = pipeline.odometry
        kiss = kiss_icp(cfg) if kiss_too else None
        frames = pipeline.frames(bag)
        while True:
            t0 = time.perf_counter()
            frame = next(frames, None)
            t1 = time.perf_counter()
            if frame is None:
                break
            c1 = time.thread_time()
            result = odometry.process(frame)  # the odometry alone: no detection, no cleaning
            t2, c2 = time.perf_counter(), time.thread_time()
            if kiss is not None:
                kiss.register_frame(frame.sweep.xyz, frame.sweep.time.astype(np.float64))
                kiss_poses.append(kiss.last_pose.copy())
            t3, c3 = time.perf_counter(), time.thread_time()
            wall["decode"] += t1 - t0
            wall["rugslam"] += t2 - t1
            wall["kiss-icp"] += t3 - t2
            cpu["rugslam"] += c2 - c1
            cpu["kiss-icp"] += c3 - c2
            stamps.append(frame.sweep.stamp_ns)
            stage_ms.append([result.timing_ms[s] for s in STAGES])
    n = len(stamps)
    estimates = {"rugslam": odometry.trajectory()}
    if kiss is not None:
        estimates["kiss-icp"] = Trajectory(np.array(stamps, np.int64), np.array(kiss_poses))
    rows = {}
    T_imu_lidar = pipeline.plan.T_imu_lidar if pipeline.plan.T_imu_lidar is not None else np.eye(4)
    for name, est in estimates.items():
        e, offset = (
            best_reference_time(est, recording, T_imu_lidar)
            if name == "kiss-icp"
            else (evaluate(est, gt), 0.0)
        )
        rows[name] = {
            "reference": offset,
            "ate": e.ate.rmse,
            "rpe_m": e.rpe_trans.rmse,
            "rpe_deg": float(np.degrees(e.rpe_rot.rmse)),
            "sweeps_per_s": n / wall[name],
            "sweeps_per_cpu_s": n / cpu[name],
            "sweeps": n,
        }
    rows["rugslam"].update(
        {f"{s}_ms": float(v) for s, v in zip(STAGES, np.mean(stage_ms, axis=0), strict=True)}
    )
    rows["rugslam"]["decode_ms"] = 1e3 * wall["decode"] / n
    rows["rugslam"]["keyframes"] = len(odometry.keyframe_list)
    rows["rugslam"]["loops"] = len(odometry.loop_closures)
    return rows, estimates["rugslam"]


def best_reference_time(est: Trajectory, recording: Path, T_imu_lidar: np.ndarray):
    """KISS-ICP's pose of a sweep may refer to another instant of it than the start (its
    deskewing picks the reference): evaluate it against the ground truth at the start, middle
    and end of the sweep (the 200 Hz IMU ground truth moved to the lidar) and keep the best,
    so the baseline is not charged for a convention. Returns (errors, offset as a fraction of
    the sweep period)."""
    imu_gt = read_tum(recording / "ground_truth" / "imu_poses_tum.txt")
    gt = Trajectory(imu_gt.stamps_ns, imu_gt.poses @ T_imu_lidar)
    period_ns = int(np.median(np.diff(est.stamps_ns)))
    best = None
    for fraction in (0.0, 0.5, 1.0):
        shifted = Trajectory(est.stamps_ns + int(fraction * period_ns), est.poses)
        errors = evaluate(shifted, gt, max_diff_s=0.003)
        if best is None or errors.ate.rmse < best[0].ate.rmse:
            best = (errors, fraction)
    return best


def table(results: dict[str, dict[str, dict[str, float]]]) -> str:
    lines = [
        "| scenario | sweeps | method | ATE RMSE (m) | RPE/sweep (m) | RPE/sweep (deg) | sweeps/s |"
        " sweeps per CPU s | deskew / registration / graph / map (ms) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario, rows in results.items():
        for name, r in rows.items():
            stages = " / ".join(f"{r[s + '_ms']:.1f}" for s in STAGES) if f"{STAGES[0]}_ms" in r else "-"
            if name == "kiss-icp":
                name = f"kiss-icp (pose at sweep {['start', 'middle', 'end'][int(2 * r['reference'])]})"
            lines.append(
                f"| {scenario} | {r['sweeps']} | {name} | {r['ate']:.3f} | {r['rpe_m']:.3f} | "
                f"{r['rpe_deg']:.3f} | {r['sweeps_per_s']:.1f} | {r['sweeps_per_cpu_s']:.1f} | {stages} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["sim00", "sim01", "sim02"])
    parser.add_argument("--duration", type=float, default=None, help="s simulated (default: full length)")
    parser.add_argument("--work", type=Path, default=Path("out/bench_lio"), help="folder for the recordings")
    parser.add_argument(
        "--config", type=Path, default=None, help="a config YAML for rugslam (default: the defaults)"
    )
    parser.add_argument("--no-kiss", action="store_true", help="rugslam alone, without KISS-ICP beside it")
    parser.add_argument(
        "--poses", type=Path, default=None, help="write rugslam's poses here (TUM, one per scenario)"
    )
    args = parser.parse_args(argv)
    try:
        cfg = load_config(args.config)
    except RugslamError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    results = {}
    for scenario in args.scenarios:
        recording = simulate(scenario, args.work, args.duration)
        results[scenario], trajectory = bench(recording, cfg, kiss_too=not args.no_kiss)
        if args.poses is not None:
            args.poses.mkdir(parents=True, exist_ok=True)
            write_tum(args.poses / f"{scenario}_tum.txt", trajectory)
        r = results[scenario]["rugslam"]
        kiss = results[scenario].get("kiss-icp")
        print(
            f"{scenario}: rugslam ATE {r['ate']:.3f} m"
            + (f", KISS-ICP ATE {kiss['ate']:.3f} m" if kiss is not None else "")
            + f", {r['keyframes']} keyframes, {r['loops']} loops, bag decoding {r['decode_ms']:.1f} ms/sweep",
            file=sys.stderr,
        )
    print(table(results))
    print(f"load average at the end: {os.getloadavg()[0]:.1f} (this machine: {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
