"""Ground and lidar detections on real KITTI HDL-64E scans, rendered top-down (no labels: for looking).

Reads ``*.bin`` scans (float32 x y z intensity, velodyne frame, z up, sensor 1.73 m above the
road), runs the configured ground segmentation and the lidar detector, and draws per scan:
ground points grey, other points by height, every cluster's box (thin, grey) and the
detections (person red, trolley blue). Prints per scan the counts and the car-sized clusters
(length 3-5.5 m, width 1.4-2.2 m, height 1.2-2 m): the parked cars the issue asks about.

    python tools/render_detection_kitti.py ../shared/data/kitti_scans -o out/det/kitti
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from rugslam.config import DetectionConfig
from rugslam.objects.detection.lidar import CLASS_NAMES, LidarDetector
from rugslam.objects.tracking.boxes import bev_corners


def car_sized(boxes: np.ndarray) -> np.ndarray:
    l, w, h = boxes[:, 4], boxes[:, 5], boxes[:, 6]
    return (l >= 3.0) & (l <= 5.5) & (w >= 1.4) & (w <= 2.2) & (h >= 1.2) & (h <= 2.0)


def render(path: Path, xyz: np.ndarray, ground: np.ndarray, found, out: Path, extent_m: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 10), dpi=110)
    near = (np.abs(xyz[:, 0]) < extent_m) & (np.abs(xyz[:, 1]) < extent_m)
    g, o = near & ground, near & ~ground
    ax.scatter(xyz[g, 0], xyz[g, 1], s=0.2, c="0.75", linewidths=0, label="ground")
    ax.scatter(xyz[o, 0], xyz[o, 1], s=0.3, c=np.clip(xyz[o, 2], -1.7, 1.5), cmap="viridis", linewidths=0)
    cls = np.argmax(found.probs, axis=1) if len(found) else np.zeros(0, int)
    cars = car_sized(found.boxes)
    for i, corners in enumerate(bev_corners(found.boxes)):
        ring = np.vstack([corners, corners[:1]])
        name = CLASS_NAMES[cls[i]]
        colour, width = {"person": ("red", 1.5), "trolley": ("blue", 1.5)}.get(name, ("0.4", 0.4))
        if cars[i] and name == "clutter":
            colour, width = "orange", 1.2
        ax.plot(ring[:, 0], ring[:, 1], color=colour, linewidth=width)
    ax.plot([0], [0], marker="^", color="k")
    ax.set_xlim(-extent_m, extent_m)
    ax.set_ylim(-extent_m, extent_m)
    ax.set_aspect("equal")
    ax.set_title(
        f"{path.name}: grey ground, colour = height; boxes: red person, blue trolley, "
        "orange car-sized cluster, grey other clusters",
        fontsize=8,
    )
    fig.tight_layout()
    fig.savefig(out / f"{path.stem}.png")
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scans", help="folder of KITTI .bin scans")
    parser.add_argument("-o", "--output", default="out/det/kitti", help="folder for the PNGs")
    parser.add_argument("--extent", type=float, default=40.0, help="m, half side of the picture")
    args = parser.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    cfg = DetectionConfig()
    detector = LidarDetector(cfg)
    for path in sorted(Path(args.scans).glob("*.bin")):
        xyz = np.fromfile(path, np.float32).reshape(-1, 4)[:, :3].astype(np.float64)
        seg = detector.ground.segment(xyz)
        t0 = time.process_time()
        found = detector.detect_clusters(xyz)
        ms = 1000 * (time.process_time() - t0)
        cls = np.argmax(found.probs, axis=1) if len(found) else np.zeros(0, int)
        near = np.hypot(xyz[:, 0], xyz[:, 1]) < 40
        road_like = near & (np.abs(xyz[:, 2] + 1.73) < 0.3)  # points at the road's height
        cars = car_sized(found.boxes)
        print(
            f"{path.name}: {len(xyz)} points, ground {seg.ground[near].mean():.2f} of those within 40 m "
            f"({seg.ground[road_like].mean():.3f} of the points at road height), {len(found)} clusters, "
            f"{int(cars.sum())} car-sized, person {int(np.sum(cls == 0))}, trolley {int(np.sum(cls == 1))}, "
            f"{ms:.0f} CPU ms"
        )
        for b in found.boxes[cars]:
            print(f"  car-sized box at x {b[0]:.1f} y {b[1]:.1f}: {b[4]:.2f} x {b[5]:.2f} x {b[6]:.2f} m")
        render(path, xyz, seg.ground, found, out, args.extent)
    return 0


if __name__ == "__main__":
    sys.exit(main())
