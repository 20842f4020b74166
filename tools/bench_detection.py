"""Lidar detection benchmark on the simulator's test scenarios (sim00..sim02; trained on sim03..sim07).

Per scenario and class: AP and recall at 0.5 m bird's-eye-view centre distance and at 3D IoU
0.25; false positives per sweep at the configured score threshold; ground segmentation
precision / recall (ground = terrain class 72) for ours and Patchwork++, overall and where
the terrain is steeper than 20 deg; CPU ms per sweep of the detector (bag decoding excluded).

Truth: ground_truth/objects.csv, boxes moved from ``map`` into the lidar frame at each sweep
start with lidar_poses_tum.txt. An actor with at least 5 lidar points within 40 m must be
found; any other actor is "don't care". Ground is scored on points within 40 m.

    python tools/bench_detection.py                         # 30 s recordings in out/det
    python tools/bench_detection.py --work out/det/full     # full length (simulated if missing)
    python tools/bench_detection.py --context               # also with the scene's memory
    python tools/bench_detection.py --classifier pointnet --thresholds 0.5 0.9 0.95   # FP, MODA per score
    python tools/bench_detection.py --cpu-side-by-side 60   # CPU ms of the shipped classifiers, interleaved

``--context`` adds rows "+ context": the same clusters through
rugslam.objects.detection.context (range images of past sweeps at the ground-truth poses:
person / trolley clusters with static evidence become clutter; clutter with motion evidence
becomes class "other"), with the CPU ms of the context step alone, the class "other"
detections per sweep and the share of them on an actor (centre within 1 m of one).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from rugslam.config import DetectionConfig, load_config
from rugslam.eval.detection import DetectionScore
from rugslam.geometry import transform_boxes
from rugslam.objects.detection.context import ContextDetector
from rugslam.objects.detection.ground import GroundError, LocalGround, PatchworkGround
from rugslam.objects.detection.lidar import CLASS_NAMES, LidarDetector
from rugslam.objects.detection.sim_sweeps import RecordingTerrain, iter_labelled_sweeps
from rugslam.objects.detection.sim_truth import read_truth
from rugslam.types import SemanticClass

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_cluster_classifier import ensure_recording  # noqa: E402

TEST_SCENARIOS = ("sim00", "sim01", "sim02")
CLASSES = {"person": int(SemanticClass.PERSON), "trolley": int(SemanticClass.TROLLEY)}
CRITERIA = ("bev:0.5", "iou:0.25")
MIN_POINTS, MAX_RANGE_M, STEEP_DEG = 5, 40.0, 20.0
#: Scores below this are dropped before AP (the curve's tail); FP/sweep uses the detector's min_score.
AP_MIN_SCORE = 0.05
#: A stricter reporting threshold, for the false positives and recall it trades.
STRICT_SCORE = 0.9
#: m, range bands (from the sensor, bird's-eye) of the recall-by-range rows: < 15, 15-25, >= 25
RANGE_BANDS_M = (15.0, 25.0)


def range_band(range_m: np.ndarray) -> np.ndarray:
    """(G,) index 0, 1, 2 of the band of RANGE_BANDS_M each range (m) falls in."""
    return np.searchsorted(np.asarray(RANGE_BANDS_M), range_m, side="right")


def band_names() -> tuple[str, ...]:
    lo, hi = RANGE_BANDS_M
    return (f"< {lo:g} m", f"{lo:g}-{hi:g} m", f">= {hi:g} m")


class GroundScore:
    """Ground-point confusion counts, overall and on steep terrain."""

    def __init__(self) -> None:
        self.counts = np.zeros((2, 3))  # [all, steep] x [tp, fp, fn]
        self.cpu_s: list[float] = []

    def add(self, pred: np.ndarray, truth: np.ndarray, steep: np.ndarray) -> None:
        for row, m in enumerate((np.ones_like(steep), steep)):
            p, t = pred[m], truth[m]
            self.counts[row] += [np.sum(p & t), np.sum(p & ~t), np.sum(~p & t)]

    def pr(self, row: int) -> tuple[float, float]:
        tp, fp, fn = self.counts[row]
        return tp / max(tp + fp, 1), tp / max(tp + fn, 1)


def truth_in_lidar(truth, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (G, 7) in the lidar frame at sweep ``index``, their classes and must-find mask."""
    objects = truth.objects.select(truth.objects.frame == index)
    boxes = transform_boxes(objects.boxes, np.linalg.inv(truth.T_map_lidar[index]))
    rng = np.hypot(boxes[:, 0], boxes[:, 1])
    return boxes, objects.classes, (objects.lidar_points >= MIN_POINTS) & (rng <= MAX_RANGE_M)


class ClassScores:
    """AP / recall per class and criterion, false positives per threshold: one detector variant."""

    def __init__(self, thresholds: list[float]) -> None:
        self.scores = {(c, k): DetectionScore(k) for c in CLASSES for k in CRITERIA}
        self.false_pos = dict.fromkeys(thresholds, 0)
        # per range band: only that band's actors must be found, the others are don't-care
        self.by_range = {(c, b): DetectionScore("bev:0.5") for c in CLASSES for b in band_names()}

    def add(self, boxes: np.ndarray, probs: np.ndarray, gt: np.ndarray, gt_cls: np.ndarray, must: np.ndarray):
        cls = np.argmax(probs, axis=1)
        for name, sem in CLASSES.items():
            k = CLASS_NAMES.index(name)
            keep = (cls == k) & (probs[:, k] >= AP_MIN_SCORE)
            mine = gt_cls == sem
            bands = range_band(np.hypot(gt[mine, 0], gt[mine, 1]))
            for b, band in enumerate(band_names()):
                self.by_range[(name, band)].add(
                    boxes[keep], probs[keep, k], gt[mine], must[mine] & (bands == b)
                )
            for crit in CRITERIA:
                tp = self.scores[(name, crit)].add(boxes[keep], probs[keep, k], gt[mine], must[mine])
                if crit == "bev:0.5":
                    # a false positive: at the reporting threshold, on no actor of its class at all
                    det = boxes[keep]
                    d = np.linalg.norm(det[:, None, :2] - gt[mine][None, :, :2], axis=-1)
                    on_any = (d <= 0.5).any(axis=1) if mine.any() else np.zeros(len(det), bool)
                    for t in self.false_pos:
                        self.false_pos[t] += int(np.sum((probs[keep, k] >= t) & ~tp & ~on_any))

    def summary(self, sweeps: int, min_score: float, suffix: str) -> dict:
        out = {f"fp_per_sweep{suffix}": self.false_pos[min_score] / max(sweeps, 1)}
        # every threshold asked for: false positives a sweep and recall @0.5 m of each class
        out[f"by_threshold{suffix}"] = {
            str(t): {"fp_per_sweep": n / max(sweeps, 1)}
            | {name: self.scores[(name, "bev:0.5")].recall(t) for name in CLASSES}
            for t, n in self.false_pos.items()
        }
        out[f"fp_per_sweep_strict{suffix}"] = self.false_pos[STRICT_SCORE] / max(sweeps, 1)
        out[f"by_range{suffix}"] = {
            f"{name} {band}": {"recall": sc.recall(min_score), "positives": sc.positives}
            for (name, band), sc in self.by_range.items()
        }
        for (name, crit), sc in self.scores.items():
            out[f"{name} {crit}{suffix}"] = {
                "ap": sc.ap(),
                "recall": sc.recall(min_score),
                "recall_strict": sc.recall(STRICT_SCORE),
                "positives": sc.positives,
            }
        return out


def bench_scenario(
    recording: Path,
    cfg: DetectionConfig,
    ground_every: int,
    log,
    context: bool = False,
    thresholds: tuple[float, ...] = (),
) -> dict:
    detector = LidarDetector(cfg)
    ctx = ContextDetector(cfg, detector) if context else None
    grounds: dict[str, LocalGround | PatchworkGround] = {"rugslam local": LocalGround(cfg)}
    try:
        grounds["Patchwork++"] = PatchworkGround(cfg)
    except GroundError as exc:  # the optional extra is not installed: score ours alone
        log(f"Patchwork++ left out: {exc}")
    truth = read_truth(recording / "ground_truth")
    terrain = RecordingTerrain(recording)
    min_score = detector.min_score  # the config's, else the weights' own
    thresholds = sorted({min_score, STRICT_SCORE, *thresholds})
    plain, with_ctx = ClassScores(thresholds), ClassScores(thresholds)
    ground_scores = {k: GroundScore() for k in grounds}
    cpu_ms, wall_ms, ctx_ms, sweeps = [], [], [], 0
    others, others_on_actor = 0, 0
    for s in iter_labelled_sweeps(recording):
        t0, w0 = time.process_time(), time.perf_counter()
        found = detector.detect_clusters(s.xyz)
        cpu_ms.append(1000 * (time.process_time() - t0))
        wall_ms.append(1000 * (time.perf_counter() - w0))
        sweeps += 1
        gt, gt_cls, must = truth_in_lidar(truth, s.index)
        plain.add(found.boxes, found.probs, gt, gt_cls, must)
        if ctx is not None:
            t0 = time.process_time()
            r = ctx.apply(found, s.xyz, s.stamp_ns, truth.T_map_lidar[s.index])
            ctx_ms.append(1000 * (time.process_time() - t0))
            with_ctx.add(r.found.boxes, r.found.probs, gt, gt_cls, must)
            moved = r.found.boxes[r.moved & (found.counts >= cfg.other_min_points)]
            others += len(moved)
            if len(moved) and len(gt):
                d = np.linalg.norm(moved[:, None, :2] - gt[None, :, :2], axis=-1)
                others_on_actor += int(np.sum(d.min(axis=1) <= 1.0))
        if s.index % ground_every == 0:
            near = np.hypot(s.xyz[:, 0], s.xyz[:, 1]) <= MAX_RANGE_M
            _, slope = terrain.truth(s.index, s.xyz[near])
            is_ground = s.semantic[near] == int(SemanticClass.TERRAIN)
            for name, method in grounds.items():
                t0 = time.process_time()
                pred = method.segment(s.xyz).ground[near]
                ground_scores[name].cpu_s.append(time.process_time() - t0)
                ground_scores[name].add(pred, is_ground, slope > STEEP_DEG)
        if sweeps % 100 == 0:
            log(f"{recording.name}: {sweeps} sweeps")
    out = {"sweeps": sweeps, "min_score": min_score, **plain.summary(sweeps, min_score, "")}
    out["cpu_ms_median"], out["cpu_ms_mean"] = float(np.median(cpu_ms)), float(np.mean(cpu_ms))
    out["wall_ms_median"] = float(np.median(wall_ms))
    if ctx is not None:
        out.update(with_ctx.summary(sweeps, min_score, " context"))
        out["context_cpu_ms_median"] = float(np.median(ctx_ms))
        out["context_cpu_ms_mean"] = float(np.mean(ctx_ms))
        out["other_per_sweep"] = others / max(sweeps, 1)
        out["other_on_actor_share"] = others_on_actor / max(others, 1)
    for name, g in ground_scores.items():
        (p, r), (ps, rs) = g.pr(0), g.pr(1)
        out[f"ground {name}"] = {"precision": p, "recall": r, "steep_precision": ps, "steep_recall": rs,
                                 "cpu_ms": 1000 * float(np.median(g.cpu_s))}  # fmt: skip
    return out


def cpu_side_by_side(recording: Path, cfg: DetectionConfig, sweeps: int) -> dict[str, float]:
    """Median CPU ms per sweep of each shipped classifier's detector (and pointnet with merging),
    interleaved sweep by sweep so that the shared machine's load weighs on all alike."""
    variants = {
        "mlp": LidarDetector(cfg.model_copy(update={"classifier": "mlp", "weights": None})),
        "pointnet": LidarDetector(cfg.model_copy(update={"classifier": "pointnet", "weights": None})),
        "pointnet + merge_splits": LidarDetector(
            cfg.model_copy(update={"classifier": "pointnet", "weights": None, "merge_splits": True})
        ),
    }
    ms: dict[str, list[float]] = {k: [] for k in variants}
    for n, s in enumerate(iter_labelled_sweeps(recording)):
        if n >= sweeps:
            break
        for name, det in variants.items():
            t0 = time.process_time()
            det.detect_clusters(s.xyz)
            ms[name].append(1000 * (time.process_time() - t0))
    return {k: float(np.median(v)) for k, v in ms.items()}


def detection_moda(r: dict, threshold: str, suffix: str) -> float:
    """1 - (misses + false positives) / must-find actors, both classes, at a score threshold:
    what a frame adds to MOTA's errors before tracking (the operating score maximises it)."""
    t = r[f"by_threshold{suffix}"][threshold]
    positives = sum(r[f"{name} bev:0.5{suffix}"]["positives"] for name in CLASSES)
    misses = sum(r[f"{name} bev:0.5{suffix}"]["positives"] * (1 - t[name]) for name in CLASSES)
    return 1.0 - (misses + t["fp_per_sweep"] * r["sweeps"]) / max(positives, 1)


def threshold_table(results: dict[str, dict]) -> list[str]:
    """Per scenario and score threshold: false positives a sweep, recall per class, detection MODA."""
    lines = []
    for suffix in ("", " context"):
        rows = [(scen, r) for scen, r in results.items() if f"by_threshold{suffix}" in r]
        if not rows or len(rows[0][1][f"by_threshold{suffix}"]) <= 2:
            continue
        lines += [
            "",
            f"| scenario | score{suffix} | FP/sweep | person recall @0.5 m | trolley recall @0.5 m "
            "| detection MODA |",
            "|---|---|---|---|---|---|",
        ]
        for scen, r in rows:
            for t, v in r[f"by_threshold{suffix}"].items():
                lines.append(
                    f"| {scen} | {t} | {v['fp_per_sweep']:.3f} | {v['person']:.3f} | {v['trolley']:.3f} "
                    f"| {detection_moda(r, t, suffix):.3f} |"
                )
    return lines


def range_table(results: dict[str, dict]) -> list[str]:
    """Per scenario and class: recall @0.5 m at the operating score in each range band (objects)."""
    heads = " | ".join(f"recall {b} (objects)" for b in band_names())
    lines = ["", f"| scenario | class | {heads} |", "|---|---|" + "---|" * len(band_names())]
    for scen, r in results.items():
        for suffix in ("", " context"):
            if f"by_range{suffix}" not in r:
                continue
            for name in CLASSES:
                cells = [r[f"by_range{suffix}"][f"{name} {b}"] for b in band_names()]
                row = " | ".join(f"{c['recall']:.3f} ({c['positives']})" for c in cells)
                lines.append(f"| {scen} | {name}{' + context' if suffix else ''} | {row} |")
    return lines


def tables(results: dict[str, dict]) -> str:
    lines = [
        "| scenario | sweeps | class | AP @0.5 m | recall @0.5 m | AP @IoU 0.25 | recall @IoU 0.25 | objects "
        f"| FP/sweep | recall @0.5 m, score >= {STRICT_SCORE} | FP/sweep, score >= {STRICT_SCORE} "
        "| CPU ms/sweep |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scen, r in results.items():
        for suffix in ("", " context"):
            if f"fp_per_sweep{suffix}" not in r:
                continue
            ms = r["cpu_ms_median"] if not suffix else r["cpu_ms_median"] + r["context_cpu_ms_median"]
            for name in CLASSES:
                a, b = r[f"{name} bev:0.5{suffix}"], r[f"{name} iou:0.25{suffix}"]
                label = name + (" + context" if suffix else "")
                lines.append(
                    f"| {scen} | {r['sweeps']} | {label} | {a['ap']:.3f} | {a['recall']:.3f} | {b['ap']:.3f} "
                    f"| {b['recall']:.3f} | {a['positives']} | {r[f'fp_per_sweep{suffix}']:.3f} "
                    f"| {a['recall_strict']:.3f} | {r[f'fp_per_sweep_strict{suffix}']:.3f} | {ms:.1f} |"
                )
    if any("other_per_sweep" in r for r in results.values()):
        lines += [
            "",
            "| scenario | context CPU ms/sweep (median, mean) | class other per sweep | other on an actor |",
            "|---|---|---|---|",
        ]
        for scen, r in results.items():
            lines.append(
                f"| {scen} | {r['context_cpu_ms_median']:.1f}, {r['context_cpu_ms_mean']:.1f} "
                f"| {r['other_per_sweep']:.3f} | {r['other_on_actor_share']:.2f} |"
            )
    lines += threshold_table(results)
    lines += range_table(results)
    lines += [
        "",
        "| scenario | ground method | precision | recall | precision > 20 deg | recall > 20 deg | CPU ms |",
        "|---|---|---|---|---|---|---|",
    ]
    for scen, r in results.items():
        for key in (k for k in r if k.startswith("ground ")):
            g = r[key]
            lines.append(
                f"| {scen} | {key[7:]} | {g['precision']:.3f} | {g['recall']:.3f} "
                f"| {g['steep_precision']:.3f} | {g['steep_recall']:.3f} | {g['cpu_ms']:.1f} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--work", default="out/det", help="folder of the test recordings (simulated if missing)"
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="s to simulate when missing (default: full)"
    )
    parser.add_argument("--scenarios", nargs="+", default=list(TEST_SCENARIOS))
    parser.add_argument("--ground-every", type=int, default=10, help="score the ground on every n-th sweep")
    parser.add_argument("--json", default=None, help="write the numbers as JSON here")
    parser.add_argument("--weights", default=None, help="classifier weights (default: the shipped ones)")
    parser.add_argument(
        "--classifier", choices=("mlp", "pointnet"), default=None, help="the shipped classifier to use"
    )
    parser.add_argument("--context", action="store_true", help="also score with the scene's memory")
    parser.add_argument("--config", default=None, help="YAML overrides; its detection section is used")
    parser.add_argument(
        "--thresholds", type=float, nargs="*", default=[],
        help="also report false positives a sweep and recall at these scores (the JSON's by_threshold)",
    )  # fmt: skip
    parser.add_argument(
        "--cpu-side-by-side", type=int, default=0, metavar="SWEEPS",
        help="only time the shipped classifiers' detectors, interleaved, on this many sweeps each",
    )  # fmt: skip
    parser.add_argument(
        "--merge-splits", action="store_true", help="detection.merge_splits on (rejoin split clusters)"
    )
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    cfg = load_config(args.config).detection
    if args.weights:
        cfg = cfg.model_copy(update={"weights": args.weights})
    if args.classifier:
        cfg = cfg.model_copy(update={"classifier": args.classifier})
    if args.merge_splits:
        cfg = cfg.model_copy(update={"merge_splits": True})
    if args.cpu_side_by_side:
        names = ("mlp", "pointnet", "pointnet + merge_splits")
        print("| scenario | sweeps | " + " | ".join(f"{k} CPU ms/sweep" for k in names) + " |")
        print("|---|---|---|---|---|")
        for scen in args.scenarios:
            recording = ensure_recording(Path(args.work), scen, args.duration)
            ms = cpu_side_by_side(recording, cfg, args.cpu_side_by_side)
            cells = " | ".join(f"{ms[k]:.1f}" for k in names)
            print(f"| {scen} | {args.cpu_side_by_side} | {cells} |")
        return 0
    results = {}
    for scen in args.scenarios:
        recording = ensure_recording(Path(args.work), scen, args.duration)
        results[scen] = bench_scenario(
            recording, cfg, args.ground_every, log, args.context, tuple(args.thresholds)
        )
        log(json.dumps(results[scen]))
    print(tables(results))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
