"""Why a `rugslam map` run's tracks miss the simulator's objects: misses by class and range.

The matching is the paper's MOTA at 0.5 m, sweep by sweep, as `rugslam eval run` counts it. Every
object it leaves unmatched is a miss "with a track near" (a reported track's centre within 1.5 m
in x-y: a track off by more than 0.5 m in 3D, often in height) or "none near" (nothing tracked
there: the detector did not find it). For the misses with a track near, the track's height error
(its box centre minus the object's, m) and box height; then the false positives per class.

    python tools/analyse_run_misses.py /tmp/data/det_train/sim03 OUT
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from rugslam.eval import mot
from rugslam.eval.run import aligned_reports, matched_sweeps, truth_on
from rugslam.eval.tracking_sim import PAPER_DIST_M, ground_truth_frames
from rugslam.eval.trajectory import evaluate
from rugslam.geometry import transform_boxes
from rugslam.io.poses import read_tum
from rugslam.objects.detection.sim_truth import read_truth
from rugslam.results import Results
from rugslam.types import class_name

NEAR_M = 1.5  # m, x-y distance within which a track counts as near a missed object
BANDS_M = (10.0, 20.0)  # m, range bands from the sensor: < 10, 10-20, >= 20


def band(range_m: float) -> str:
    lo, hi = BANDS_M
    return f"< {lo:g} m" if range_m < lo else f"{lo:g}-{hi:g} m" if range_m < hi else f">= {hi:g} m"


def analyse(sim: Path, out: Path) -> tuple[Counter, Counter, np.ndarray]:
    """(objects and misses per (class, band, kind), false positives per class, (K, 2) height error
    and box height of the tracks near a missed object)."""
    run, truth = Results.load(out), read_truth(sim / "ground_truth")
    alignment = evaluate(run.trajectory, read_tum(sim / "ground_truth" / "lidar_poses_tum.txt")).alignment
    truth_run = truth_on(truth, matched_sweeps(run.trajectory.stamps_ns, truth.stamps_ns, out))
    reports = aligned_reports(run.tracks, alignment)
    state, counts, false_pos, near = mot._ClearState(), Counter(), Counter(), []
    for k, ((gid, gcls, gbox), rep) in enumerate(zip(ground_truth_frames(truth_run), reports, strict=True)):
        dist = mot.euclidean_distance(gbox[:, :3], rep.boxes[:, :3], PAPER_DIST_M).reshape(len(gid), -1)
        m = mot._match_frame(mot.FrameDistances(gid, rep.ids, dist, gcls, rep.classes), state)
        in_sensor = transform_boxes(gbox, np.linalg.inv(truth_run.T_map_lidar[k]))
        matched = np.zeros(len(gid), bool)
        matched[m.rows] = True
        xy = np.linalg.norm(gbox[:, None, :2] - rep.boxes[None, :, :2], axis=-1).reshape(len(gid), -1)
        for i in range(len(gid)):
            key = (class_name(int(gcls[i])), band(float(np.hypot(*in_sensor[i, :2]))))
            counts[(*key, "objects")] += 1
            if matched[i]:
                continue
            j = int(np.argmin(xy[i])) if xy.shape[1] else -1
            if j >= 0 and xy[i, j] <= NEAR_M:
                counts[(*key, "missed, a track near")] += 1
                near.append((rep.boxes[j, 2] - gbox[i, 2], rep.boxes[j, 6]))
            else:
                counts[(*key, "missed, none near")] += 1
        unmatched = np.ones(len(rep.ids), bool)
        unmatched[m.cols] = False
        false_pos.update(class_name(int(c)) for c in rep.classes[unmatched])
    return counts, false_pos, np.array(near).reshape(-1, 2)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sim", type=Path, help="a `rugslam sim` recording (ground_truth/)")
    ap.add_argument("out", type=Path, help="the `rugslam map` run's output folder")
    args = ap.parse_args(argv)
    counts, false_pos, near = analyse(args.sim, args.out)
    print("| class | range | objects | missed, a track near | missed, none near |")
    print("|---|---|---|---|---|")
    for cls, rng in sorted({k[:2] for k in counts}):
        row = [counts[(cls, rng, kind)] for kind in ("objects", "missed, a track near", "missed, none near")]
        print(f"| {cls} | {rng} | " + " | ".join(map(str, row)) + " |")
    misses = sum(v for k, v in counts.items() if k[2] != "objects")
    print(f"\n{misses} misses, {len(near)} of them with a track within {NEAR_M:g} m")
    if len(near):
        dz = np.percentile(near[:, 0], [10, 50, 90])
        print(f"those tracks: height error p10 / p50 / p90 {dz[0]:.2f} / {dz[1]:.2f} / {dz[2]:.2f} m, "
              f"box height median {np.median(near[:, 1]):.2f} m")  # fmt: skip
    print("false positives (rows) per class: " + ", ".join(f"{c} {n}" for c, n in sorted(false_pos.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
