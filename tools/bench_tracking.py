"""KITTI tracking benchmark: rugslam's fusion tracker, its lidar-only mode and AB3DMOT, side by side.

    python tools/bench_tracking.py [--data ../shared/data/kitti_tracking] [--seqs ...] [--cv]

Prints a markdown table (Car and Pedestrian; HOTA under TrackEval's 2D-box protocol, sAMOTA /
AMOTA / MOTA at 3D IoU 0.25 as AB3DMOT evaluates, devkit MOTA at 2D IoU 0.5) and the trackers'
frames per second (tracker alone: detections already in memory, one core, no evaluation).

Parameters. The generic values (TrackingConfig.classes["default"]) are reasoned, not fitted
(see ClassTrackingConfig's docstring): gates from detector noise and 10 Hz motion without
ego-motion compensation, min_hits 3 and max_coast 5 from the paper. ``--cv`` chooses two of them
per class by leave-one-sequence-out cross-validation: for each sequence, the grid value that
maximises the summed 3D-IoU MOTA counts of the other nine is applied to it, and the held-out
results are summed; it prints the values chosen per fold, so a choice that depends on which
sequence is held out shows. All 10 folds chose the same values per class (car: gate_3d_b_m 3,
lidar_birth_min_score 4; pedestrian: gate_3d_b_m 1, the paper's birth rule), and those are the
``car`` and ``pedestrian`` entries of the defaults; ``--cv`` starts from the generic entry.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path
from tempfile import TemporaryDirectory

from rugslam.config import TrackingConfig
from rugslam.eval.kitti_tracking import _clear_all, _prepare, _sum, evaluate_class, load_sequences
from rugslam.objects.tracking.kitti import track_kitti

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti_tracking"
METHODS = [
    ("rugslam fusion", "rugslam", True),
    ("rugslam lidar-only", "rugslam", False),
    ("AB3DMOT", "ab3dmot", True),
]
CV_GRID = {"gate_3d_b_m": [1.0, 2.0, 3.0], "lidar_birth_min_score": [None, 2.0, 4.0]}


def run(data: Path, seqs, method: str, camera: bool, cfg: TrackingConfig, out: Path):
    return track_kitti(data, out, seqs, ("Car", "Pedestrian"), method, camera, cfg)


def table(data: Path, seqs, cfg: TrackingConfig) -> str:
    lines = [
        "| tracker | class | HOTA | sAMOTA | AMOTA | MOTA 3D best thr. | MOTA 3D | MOTA 2D | MOTP 2D "
        "| IDSW | FRAG | FP | FN |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    speed = []
    with TemporaryDirectory() as tmp:
        for label, method, camera in METHODS:
            out = Path(tmp) / label.replace(" ", "_")
            r = run(data, seqs, method, camera, cfg, out)
            speed.append(f"| {label} | {r.fps:.0f} |")
            evaluated = load_sequences(data / "label_02", out, seqs)
            for cls in ("car", "pedestrian"):
                e = evaluate_class(evaluated, cls)
                c3, c2, avg = e.clear_3d, e.clear_2d, e.recall_avg
                pct = [100 * v for v in (avg.samota, avg.amota, avg.best_mota, c3.mota, c2.mota, c2.motp)]
                cells = [
                    label,
                    cls,
                    f"{e.hota.hota:.3f}",
                    *(f"{v:.2f}" for v in pct),
                    c3.idsw,
                    c3.frag,
                    c3.fp,
                    c3.fn,
                ]
                lines.append("| " + " | ".join(str(v) for v in cells) + " |")
    return "\n".join(
        lines + ["", "| tracker | frames/s (tracker alone, both classes) |", "|---|---|"] + speed
    )


def cross_validate(data: Path, seqs, base: TrackingConfig) -> str:
    """Leave-one-sequence-out choice of the CV_GRID parameters for the fusion tracker (car + pedestrian)."""
    names = list(CV_GRID)
    combos = list(itertools.product(*CV_GRID.values()))
    per_seq = {}  # combo -> seq -> cls -> KittiClear
    with TemporaryDirectory() as tmp:
        for combo in combos:
            entry = base.for_class("default").model_copy(update=dict(zip(names, combo, strict=True)))
            cfg = base.model_copy(update={"classes": {"car": entry, "pedestrian": entry}})
            out = Path(tmp) / "cv"
            run(data, seqs, "rugslam", True, cfg, out)
            ev = load_sequences(data / "label_02", out, seqs)
            per_seq[combo] = {
                s.name: {c: _clear_all([_prepare(s, c, True)], 0.25, None) for c in ("car", "pedestrian")}
                for s in ev
            }
    lines = [f"leave-one-sequence-out over {names}:"]
    held = {c: [] for c in ("car", "pedestrian")}
    for s in seqs:
        for c in ("car", "pedestrian"):
            rest = {k: _sum([v[o][c] for o in seqs if o != s]) for k, v in per_seq.items()}
            best = max(rest, key=lambda k: rest[k].mota if rest[k].n_gt else -1e9)
            held[c].append(per_seq[best][s][c])
            lines.append(f"  held out {s} {c}: chose {dict(zip(names, best, strict=True))}")
    for c, parts in held.items():
        lines.append(f"  held-out MOTA (3D) {c}: {100 * _sum(parts).mota:.2f}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--seqs", nargs="+", default=None)
    ap.add_argument("--cv", action="store_true", help="leave-one-sequence-out check of two parameters")
    args = ap.parse_args()
    seqs = args.seqs or sorted(p.stem for p in (args.data / "calib").glob("*.txt"))
    t0 = time.time()
    print(table(args.data, seqs, TrackingConfig()))
    if args.cv:
        print()
        print(cross_validate(args.data, seqs, TrackingConfig()))
    print(f"\n({len(seqs)} sequences, {time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
