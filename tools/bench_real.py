"""Benchmark: `rugslam map` with its defaults on real recordings nobody prepared for it.

    python tools/bench_real.py [--data ../shared/data] [--work out/bench_real] [--config overrides.yaml]

- balm_lidar: a real lidar-only recording (2 Hz, no IMU, no ring, no point time, a
  non-repetitive pattern, turns of up to 50 degrees between scans) with the source's own
  lidar-inertial poses: ATE after SE(3) alignment, path length against the reference's, and
  the run's failed / recovered registrations, and the confirmed tracks it reports (all false:
  nothing moves in that scene);
- kitti_scans: six consecutive real HDL-64E scans (no ground truth): each scan-to-scan motion
  of the run against a plain small_gicp scan-to-scan registration (GICP, 0.25 m voxels, from
  the identity), in cm and degrees.
The rows print as a Markdown table (the README's).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np
import small_gicp
from kitti_scans_clean import map_kitti_scans  # tools/, beside this script

from rugslam.config import Config, load_config
from rugslam.eval.trajectory import evaluate
from rugslam.geometry import rotation_angle
from rugslam.io.kitti_scans import read_kitti_scan
from rugslam.io.labels import MOVING, read_labels
from rugslam.io.poses import read_tum
from rugslam.pipeline import run_map


def path_length(poses: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).sum())


def balm(data: Path, work: Path, cfg: Config) -> dict:
    out = work / "balm"
    started = time.perf_counter()
    run = run_map(data / "balm_lidar" / "bag", out, cfg)
    wall = time.perf_counter() - started
    ref = read_tum(data / "balm_lidar" / "reference_tum.txt")
    est = read_tum(out / "poses_tum.txt")
    errors = evaluate(est, ref)
    labels = np.concatenate([read_labels(f) for f in sorted((out / "labels").glob("*.label"))])
    return {
        "moving_pct": 100.0 * float(np.mean(labels == MOVING)),
        "ate_m": errors.ate.rmse,
        "length_m": path_length(est.poses),
        "ref_length_m": path_length(ref.poses),
        "failed": run.failed_registrations,
        "recovered": run.recovered_registrations,
        "sweeps": len(run.sweeps),
        "sweeps_per_s": len(run.sweeps) / wall,
        "tracks": len({r["track_id"] for r in csv.DictReader((out / "tracks.csv").open())}),
    }


def plain_scan_to_scan(scans: list[Path]) -> list[np.ndarray]:
    """T_{k-1}_k of each consecutive pair by small_gicp alone."""
    clouds = []
    for path in scans:
        xyz, _ = read_kitti_scan(path)
        r = np.linalg.norm(xyz, axis=1)
        clouds.append(small_gicp.preprocess_points(xyz[(r > 1.0) & (r < 100.0)], 0.25, num_neighbors=10))
    motions = []
    for (target, tree), (source, _) in zip(clouds[:-1], clouds[1:], strict=True):
        result = small_gicp.align(
            target, source, tree, registration_type="GICP", max_correspondence_distance=1.0
        )
        motions.append(np.asarray(result.T_target_source))
    return motions


def kitti(data: Path, work: Path) -> dict:
    scans = sorted((data / "kitti_scans").glob("*.bin"))
    map_kitti_scans(data / "kitti_scans", work / "kitti", objects=True)  # as `rugslam map` runs
    est = read_tum(work / "kitti" / "map" / "poses_tum.txt").poses
    ours = [np.linalg.inv(a) @ b for a, b in zip(est[:-1], est[1:], strict=True)]
    trans_cm, rot_deg = [], []
    for T_ours, T_ref in zip(ours, plain_scan_to_scan(scans), strict=True):
        E = np.linalg.inv(T_ref) @ T_ours
        trans_cm.append(100.0 * float(np.linalg.norm(E[:3, 3])))
        rot_deg.append(math.degrees(rotation_angle(E[:3, :3])))
    step_m = [float(np.linalg.norm(T[:3, 3])) for T in ours]
    return {
        "pairs": len(ours),
        "max_cm": max(trans_cm),
        "max_deg": max(rot_deg),
        "mean_step_m": float(np.mean(step_m)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("../shared/data"))
    parser.add_argument("--work", type=Path, default=Path("out/bench_real"))
    parser.add_argument("--config", type=Path, default=None, help="YAML overrides of the defaults (balm)")
    args = parser.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    b = balm(args.data, args.work, load_config(args.config))
    k = kitti(args.data, args.work)
    setting = "defaults" if args.config is None else f"defaults + {args.config.name} on balm"
    print(f"| recording | measure | rugslam ({setting}) | goal |")
    print("|---|---|---|---|")
    print(f"| balm_lidar ({b['sweeps']} scans, 2 Hz, no IMU) | ATE RMSE (m) | {b['ate_m']:.3f} | < 0.10 |")
    ratio = 100 * (b["length_m"] / b["ref_length_m"] - 1)
    print(
        f"| balm_lidar | path length (m) | {b['length_m']:.2f} (reference {b['ref_length_m']:.2f}, "
        f"{ratio:+.1f} %) | within 2 % |"
    )
    print(f"| balm_lidar | failed / recovered registrations | {b['failed']} / {b['recovered']} | - |")
    print(f"| balm_lidar (a static scene) | points labelled moving (%) | {b['moving_pct']:.3f} | 0 |")
    print(f"| balm_lidar (a static scene) | confirmed tracks (all false) | {b['tracks']} | 0 |")
    print(
        f"| kitti_scans ({k['pairs']} pairs, HDL-64E) | largest difference from plain small_gicp "
        f"scan-to-scan | {k['max_cm']:.2f} cm, {k['max_deg']:.3f} deg (steps of {k['mean_step_m']:.2f} m) | "
        "< 2 cm |"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
