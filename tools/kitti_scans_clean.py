"""Before/after picture of `rugslam map` cleaning the six real KITTI scans (no IMU, no labels).

    python tools/kitti_scans_clean.py [--data ../shared/data/kitti_scans] [--work out/kitti_clean]
                                      [--objects] [-o out/map/kitti_scans.png]

The scans become a lidar-only bag mapped with the defaults (without detection unless
``--objects``: then only the residual + free-space test can remove anything, and what it
removes from walls, parked cars and road is what it would wrongly eat). Prints the share of
points removed per scan and draws the bird's-eye view: kept points grey, removed ones red.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rugslam.geometry import transform_points
from rugslam.io.kitti_scans import read_kitti_scan, write_scans_bag
from rugslam.io.labels import label_path, read_labels
from rugslam.io.poses import read_tum
from rugslam.pipeline import MapRun, run_map

REPO = Path(__file__).resolve().parents[1]
MOVING = 251


def map_kitti_scans(
    folder: Path, work: Path, count: int | None = None, objects: bool = False
) -> tuple[MapRun, list[np.ndarray], list[np.ndarray]]:
    """`rugslam map` on the first ``count`` scans (a bag in ``work``, outputs in ``work/map``):
    the run, each scan's points in ``map`` and its labels (9 static, 251 moving, 0 unused)."""
    scans = sorted(Path(folder).glob("*.bin"))[:count]
    if not (work / "bag").exists():
        write_scans_bag(scans, work / "bag")
    run = run_map(work / "bag", work / "map", objects=objects)
    poses = read_tum(work / "map" / "poses_tum.txt").poses
    clouds = [transform_points(T, read_kitti_scan(f)[0]) for T, f in zip(poses, scans, strict=True)]
    labels = [read_labels(label_path(work / "map" / "labels", k)) for k in range(len(scans))]
    return run, clouds, labels


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "kitti_scans")
    ap.add_argument("--work", type=Path, default=REPO / "out" / "kitti_clean")
    ap.add_argument("--objects", action="store_true", help="also detect and track (the default run)")
    ap.add_argument("-o", "--output", type=Path, default=REPO / "out" / "map" / "kitti_scans.png")
    args = ap.parse_args()
    _, clouds, labels = map_kitti_scans(args.data, args.work, objects=args.objects)
    dynamic = [lab == MOVING for lab in labels]
    for k, d in enumerate(dynamic):
        print(f"scan {k}: {int(d.sum())} of {len(d)} points removed ({100 * d.mean():.3f} %)")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts, dyn = np.concatenate(clouds), np.concatenate(dynamic)
    keep = ~dyn & (np.random.default_rng(0).random(len(pts)) < 0.3)  # a third of the kept, for speed
    fig, axes = plt.subplots(1, 2, figsize=(16, 8), sharex=True, sharey=True)
    for ax, title, show_removed in (
        (axes[0], "before: all points", False),
        (axes[1], "after: removed in red", True),
    ):
        sel = keep | (dyn & (not show_removed))
        ax.plot(pts[sel, 0], pts[sel, 1], ",", color="0.45", alpha=0.5)
        if show_removed:
            ax.scatter(pts[dyn, 0], pts[dyn, 1], s=6, c="red")
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.set_xlim(-40, 45)
        ax.set_ylim(-30, 30)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=80, bbox_inches="tight")
    print(f"picture: {args.output}")


if __name__ == "__main__":
    main()
