"""The paper's simulation table: rugslam's fusion tracker vs AB3DMOT on identical simulated detections.

    nice -n 10 python tools/bench_tracking_sim.py [--cache out/sim] [--test-cache DIR] [--duration 30]

Recordings: ``rugslam sim NAME --duration S`` for sim00..sim07, cached under --cache (recorded
when missing; the simulator ray-casts, so 30 s take about 3-4 minutes each on a shared core).
Detections: :class:`SimDetector` with the configured misses, false positives, noise and class
confusion (TrackingConfig.sim_detector, printed), the same for every tracker. Tracking in
``map`` with the ground-truth lidar poses (the pipeline passes its estimated ones).

Parameters are chosen on sim03..sim07 only and then applied, unchanged, to sim00..sim02:
- rugslam: the grid GRID_FUSION over the person and trolley entries (both get the same
  values), maximising the paper's MOTA summed (as counts) over sim03..sim07; min_hits 3 and
  max_coast 5 stay the paper's;
- AB3DMOT: the grid GRID_AB3DMOT over its affinity threshold and max_age (min_hits as
  published: 1 for people, 3 for vehicles), by the same criterion, so the baseline is tuned on
  the same data as rugslam.
Metrics: the paper's MOTA / MOTP (m) / OCA at 0.5 m; CLEAR MOTA, IDSW, FRAG, FP, FN and IDF1 at
3D IoU 0.25; HOTA on 3D IoU (see rugslam.objects.tracking.sim). Ground truth: actors hit by at
least one lidar point in the sweep.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

from rugslam.config import TrackingConfig
from rugslam.eval.tracking_sim import SimScores, score
from rugslam.objects.detection import SimDetector, SimTruth, read_truth
from rugslam.objects.tracking.sim import track_ab3dmot, track_fusion
from rugslam.types import DYNAMIC_CLASSES

REPO = Path(__file__).resolve().parents[1]
TRAIN = ("sim03", "sim04", "sim05", "sim06", "sim07")
TEST = ("sim00", "sim01", "sim02")
GRID_FUSION = {"gate_3d_b_m": [0.5, 1.0, 2.0, 3.0, 5.0], "gate_lidar_img_b_px": [5.0, 10.0, 20.0, 40.0, 80.0]}
GRID_AB3DMOT = {"ab3dmot_threshold": [-0.9, -0.8, -0.6, -0.4, -0.2, 0.0], "ab3dmot_max_age": [2, 4]}
SIM_CLASSES = ("person", "trolley")
CLASS_IDS = [int(c) for c in DYNAMIC_CLASSES]


def recording(cache: Path, name: str, duration_s: float) -> SimTruth:
    """The cached recording's ground truth, recorded first when missing."""
    out = cache / name
    if not (out / "ground_truth" / "objects.csv").is_file():
        from rugslam.sim.record import record
        from rugslam.sim.scenario import load_scenario

        print(f"recording {name} ({duration_s:.0f} s) into {out} ...", flush=True)
        record(load_scenario(name), out, duration_s=duration_s, progress=False)
    return read_truth(out / "ground_truth")


def with_classes(cfg: TrackingConfig, **values) -> TrackingConfig:
    """``cfg`` with ``values`` set in the person and trolley entries (from their current values)."""
    classes = dict(cfg.classes)
    for name in SIM_CLASSES:
        classes[name] = cfg.for_class(name).model_copy(update=values)
    return cfg.model_copy(update={"classes": classes})


def run(method: str, cfg: TrackingConfig, truth: SimTruth, frames) -> SimScores:
    if method == "ab3dmot":
        return score(truth, track_ab3dmot(cfg, frames, CLASS_IDS))
    camera = (
        truth if method == "rugslam" else SimTruth(truth.objects, truth.stamps_ns, truth.T_map_lidar, None)
    )
    return score(truth, track_fusion(cfg, camera, frames))


def choose(method: str, grid: dict, cfg: TrackingConfig, data) -> tuple[dict, TrackingConfig, str]:
    """The grid point with the best summed paper MOTA over ``data`` (truth, frames) pairs, and every score."""
    best, best_mota, lines = None, -float("inf"), []
    for combo in itertools.product(*grid.values()):
        values = dict(zip(grid, combo, strict=True))
        trial = with_classes(cfg, **values)
        total = sum((run(method, trial, t, f) for t, f in data[1:]), run(method, trial, *data[0]))
        lines.append(f"  {values}: MOTA {100 * total.paper.mota:.2f}")
        if total.paper.mota > best_mota:
            best, best_mota = values, total.paper.mota
    return best, with_classes(cfg, **best), "\n".join(lines)


def row(label: str, scene: str, s: SimScores) -> str:
    p, c = s.paper, s.clear
    cells = [
        label, scene, f"{100 * p.mota:.2f}", f"{p.motp:.3f}", f"{100 * p.oca:.2f}", f"{100 * c.mota:.2f}",
        c.idsw, c.frag, c.fp, c.fn, f"{100 * s.identity.idf1:.2f}", f"{s.hota.hota:.3f}",
    ]  # fmt: skip
    return "| " + " | ".join(str(v) for v in cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=REPO / "out" / "sim", help="folder of cached recordings")
    ap.add_argument(
        "--test-cache",
        type=Path,
        default=None,
        help="folder of the sim00..sim02 recordings, e.g. full-length ones (default: --cache)",
    )
    ap.add_argument("--duration", type=float, default=30.0, help="s simulated per scenario when recording")
    ap.add_argument("--seed", type=int, default=None, help="detector seed (default: the config's)")
    args = ap.parse_args()
    t0 = time.time()
    base = TrackingConfig()
    det_cfg = (
        base.sim_detector if args.seed is None else base.sim_detector.model_copy(update={"seed": args.seed})
    )
    detector = SimDetector(det_cfg)
    data = {}
    for name in TRAIN + TEST:
        cache = args.test_cache if (name in TEST and args.test_cache is not None) else args.cache
        truth = recording(cache, name, args.duration)
        data[name] = (truth, detector.detect(truth))
    train = [data[n] for n in TRAIN]
    fusion_choice, fusion_cfg, fusion_grid = choose("rugslam", GRID_FUSION, base, train)
    ab_choice, ab_cfg, ab_grid = choose("ab3dmot", GRID_AB3DMOT, base, train)
    print(f"detector: {det_cfg.model_dump()}")
    print(f"paper MOTA on {', '.join(TRAIN)}:\nrugslam\n{fusion_grid}\nAB3DMOT\n{ab_grid}")
    print(f"chosen: rugslam {fusion_choice}; AB3DMOT {ab_choice}\n")
    print(
        "| tracker | scenario | MOTA (paper) | MOTP (m) | OCA | CLEAR MOTA 3D | IDSW | FRAG | FP | FN "
        "| IDF1 | HOTA |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    speed = []
    for label, method, cfg in (
        ("rugslam fusion", "rugslam", fusion_cfg),
        ("rugslam lidar-only", "lidar", fusion_cfg),
        ("AB3DMOT", "ab3dmot", ab_cfg),
    ):
        t1 = time.perf_counter()
        per = {n: run(method, cfg, *data[n]) for n in TEST}
        seconds = time.perf_counter() - t1
        speed.append(f"| {label} | {sum(len(data[n][1]) for n in TEST) / seconds:.0f} |")
        for n in TEST:
            print(row(label, n, per[n]))
        total = per[TEST[0]] + per[TEST[1]] + per[TEST[2]]
        print(row(label, "+".join(TEST), total))
    print("\n| tracker | frames/s (tracking + scoring) |\n|---|---|\n" + "\n".join(speed))
    frames = sum(len(data[n][1]) for n in TEST)
    print(f"\n({frames} test sweeps, {time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
