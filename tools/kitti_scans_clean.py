"""Before/after picture of cleaning the six real KITTI scans (residual + free space only, no tracks).

    python tools/kitti_scans_clean.py [--data ../shared/data/kitti_scans] [-o out/map/kitti_scans.png]

Prints the share of points removed per scan and draws the bird's-eye view: every kept point
grey, every removed point red and enlarged, so what the cleaning eats is visible.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rugslam.mapping.kitti_scans import clean_scans

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "kitti_scans")
    ap.add_argument("-o", "--output", type=Path, default=REPO / "out" / "map" / "kitti_scans.png")
    args = ap.parse_args()
    clouds, dynamic, _ = clean_scans(args.data)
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
