"""Why the lidar detector misses actors and what its false positives are, on a labelled recording.

For every must-find actor (>= 5 lidar points within 40 m, as tools/bench_detection.py) of the
sampled sweeps, the fate of its points: lost to the ground, outside the clustered height band,
in too small a cluster, split over clusters (over-segmentation), merged with static points
(under-segmentation), then what the classifier said about its main cluster. For every false
positive (an actor class at score >= 0.5 with no actor of that class within 0.5 m) the static
class most of its points have (trunk, vegetation, rock, terrain) and its point count and range.

    python tools/analyse_detection_errors.py out/det/sim00 --every 3
    python tools/analyse_detection_errors.py /tmp/data/det_train/sim03 --context   # the scene's memory

``--context`` instead sorts every cluster of the sampled sweeps by what it truly is (a moving
actor, an actor standing still (< 0.2 m/s), trunk, vegetation, rock, terrain) and by what the
classifier said (actor class or clutter), and counts how many have static and motion evidence
(rugslam.objects.detection.context, ground-truth poses; "moving" counts the clusters with
enough points and an object's size, as class "other" takes them): the rates its rules trade.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from rugslam.config import DetectionConfig, load_config
from rugslam.objects.detection.context import SceneMemory
from rugslam.objects.detection.lidar import CLASS_NAMES, LidarDetector, cluster_sweep
from rugslam.objects.detection.sim_sweeps import iter_labelled_sweeps
from rugslam.objects.detection.sim_truth import read_truth
from rugslam.types import SemanticClass

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detection import CLASSES, truth_in_lidar  # noqa: E402

_NAME = {int(c): c.name.lower() for c in SemanticClass}


def analyse(recording: Path, cfg: DetectionConfig, every: int, min_score: float = 0.5) -> dict:
    """Counts of miss causes per class and of false-positive sources (see the module doc)."""
    detector = LidarDetector(cfg)
    truth = read_truth(recording / "ground_truth")
    fate: dict[str, Counter] = {}
    fp_src: Counter = Counter()
    fp_points: list[int] = []
    fp_range: list[float] = []
    miss_points: list[int] = []
    for s in iter_labelled_sweeps(recording, every):
        sweep = cluster_sweep(s.xyz, detector.ground, cfg)
        found = detector.detect_clusters(s.xyz)
        labels = found.labels
        gt, gt_cls, must = truth_in_lidar(truth, s.index)
        ids = truth.objects.select(truth.objects.frame == s.index).ids
        cls = np.argmax(found.probs, axis=1)
        seg = detector.ground.segment(s.xyz)
        for g in np.flatnonzero(must):
            name = "person" if gt_cls[g] == int(SemanticClass.PERSON) else "trolley"
            rng = float(np.hypot(*gt[g, :2]))
            name = f"{name} {'< 15 m' if rng < 15 else '15-25 m' if rng < 25 else '>= 25 m'}"
            fate.setdefault(name, Counter())
            mine = s.instance == ids[g]
            n = int(mine.sum())
            if n == 0:
                fate[name]["no points"] += 1
                continue
            lab = labels[mine]
            in_cl = lab[lab >= 0]
            if len(in_cl) == 0:
                h = seg.height[mine]
                if np.mean(seg.ground[mine]) > 0.5:
                    fate[name]["lost: ground"] += 1
                elif np.mean((h < cfg.min_height_m) | (h > cfg.max_height_m)) > 0.5:
                    fate[name]["lost: height band"] += 1
                else:
                    fate[name]["lost: cluster too small"] += 1
                miss_points.append(n)
                continue
            main = np.bincount(in_cl).argmax()
            share = np.mean(lab == main)
            purity = np.mean(s.instance[labels == main] == ids[g])
            k = CLASS_NAMES.index(name.split()[0])
            d = np.hypot(*(found.boxes[main, :2] - gt[g, :2]))
            said = CLASS_NAMES[cls[main]]
            if purity < 0.6:
                why = "merged with static"
            elif share < 0.6:
                why = "split"
            elif cls[main] == k and found.probs[main, k] >= min_score:
                why = "found" if d <= 0.5 else "found, centre > 0.5 m"
            else:
                why = f"called {said}"
            fate[name][why] += 1
            if why != "found":
                miss_points.append(n)
        for name in CLASSES:
            k = CLASS_NAMES.index(name)
            mine = gt_cls == CLASSES[name]
            for c in np.flatnonzero((cls == k) & (found.probs[:, k] >= min_score)):
                d = np.hypot(*(gt[mine, :2] - found.boxes[c, :2]).T) if mine.any() else np.zeros(0)
                if np.any(d <= 0.5):
                    continue
                sem = s.semantic[labels == c]
                inst = s.instance[labels == c]
                if np.any(inst > 0):
                    src = "actor of the other class or off-centre"
                else:
                    src = _NAME.get(int(np.bincount(sem).argmax()), "?")
                fp_src[f"{name} <- {src}"] += 1
                fp_points.append(int(found.counts[c]))
                fp_range.append(float(np.hypot(*found.boxes[c, :2])))
        del sweep
    return {
        "fate": {k: dict(v) for k, v in sorted(fate.items())},
        "false_positives": dict(fp_src),
        "fp_points_quartiles": np.percentile(fp_points, [25, 50, 75]).tolist() if fp_points else [],
        "fp_range_quartiles_m": np.percentile(fp_range, [25, 50, 75]).tolist() if fp_range else [],
        "missed_actor_points_quartiles": np.percentile(miss_points, [25, 50, 75]).tolist()
        if miss_points
        else [],
    }


def actor_speeds(truth, index: int, ids: np.ndarray, lag: int = 5) -> np.ndarray:
    """(G,) m/s horizontal speed of the actors ``ids`` at sweep ``index`` over the ``lag`` sweeps before."""
    o = truth.objects
    now = o.select(o.frame == index)
    before = o.select(o.frame == max(index - lag, 0))
    dt = max(index - max(index - lag, 0), 1) * 0.1  # the simulator's lidar: 10 Hz
    out = np.zeros(len(ids))
    for g, i in enumerate(ids):
        a, b = now.boxes[now.ids == i], before.boxes[before.ids == i]
        if len(a) and len(b):
            out[g] = float(np.hypot(*(a[0, :2] - b[0, :2]))) / dt
    return out


def analyse_context(
    recording: Path, cfg: DetectionConfig, every: int, variants: list[dict[str, float]]
) -> dict:
    """Per rule variant (overrides of ``cfg.context``), counts of static / motion evidence per true
    kind of cluster and classifier verdict (module doc); evidence computed once for all variants."""
    detector = LidarDetector(cfg)
    memory = SceneMemory(cfg.context)
    truth = read_truth(recording / "ground_truth")
    rules = [cfg.context.model_copy(update=v) for v in variants]
    tables: list[dict[str, Counter]] = [{} for _ in rules]
    sweeps = 0
    for s in iter_labelled_sweeps(recording):
        T = truth.T_map_lidar[s.index]
        if s.index % every == 0 and len(memory):
            sweeps += 1
            found = detector.detect_clusters(s.xyz)
            ev = memory.evidence(s.xyz, found.labels, len(found), T, s.stamp_ns)
            cls = np.argmax(found.probs, axis=1)
            objects = truth.objects.select(truth.objects.frame == s.index)
            speed = dict(zip(objects.ids.tolist(), actor_speeds(truth, s.index, objects.ids), strict=True))
            kinds = []
            for c in range(len(found)):
                inst = s.instance[found.labels == c]
                actor = np.bincount(inst).argmax() if np.mean(inst > 0) >= 0.5 else 0
                if actor:
                    kind = "actor moving" if speed.get(int(actor), 0.0) >= 0.2 else "actor standing"
                else:
                    kind = _NAME.get(int(np.bincount(s.semantic[found.labels == c]).argmax()), "?")
                said = "actor class" if cls[c] != len(CLASS_NAMES) - 1 else "clutter"
                kinds.append(f"{kind} / called {said}")
            # "other" candidates as ContextDetector takes them: enough points, an object's size
            reportable = found.counts >= cfg.other_min_points
            for rule, table in zip(rules, tables, strict=True):
                static, moving = ev.static(rule), ev.moving(rule)
                moving &= ~static & reportable & (found.boxes[:, 4:6].max(axis=1) <= rule.other_max_length_m)
                for c, key in enumerate(kinds):
                    row = table.setdefault(key, Counter())
                    row["clusters"] += 1
                    row["static"] += int(static[c])
                    row["moving"] += int(moving[c])
        memory.remember(s.xyz, T, s.stamp_ns)
    return {
        "sweeps": sweeps,
        "variants": [
            {"rule": v, "counts": {k: dict(r) for k, r in sorted(t.items())}}
            for v, t in zip(variants, tables, strict=True)
        ],
    }


def parse_variants(vary: list[str]) -> list[dict[str, float]]:
    """``KEY=V1,V2`` strings -> every combination as a list of overrides (one empty: the config)."""
    out: list[dict[str, float]] = [{}]
    for item in vary:
        key, _, values = item.partition("=")
        out = [{**o, key: float(v)} for o in out for v in values.split(",")]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", help="a simulator recording folder (bag/ and ground_truth/)")
    parser.add_argument("--every", type=int, default=3, help="use every n-th sweep")
    parser.add_argument("--weights", default=None)
    parser.add_argument("--config", default=None, help="YAML overrides; its detection section is used")
    parser.add_argument("--context", action="store_true", help="the scene's memory evidence per true kind")
    parser.add_argument(
        "--vary", action="append", default=[], metavar="KEY=V1,V2",
        help="with --context: detection.context values to compare (repeatable; every combination)",
    )
    args = parser.parse_args(argv)
    rec = Path(args.recording)
    if not (rec / "ground_truth" / "objects.csv").is_file():
        print(f"error: {rec} is not a simulator recording", file=sys.stderr)
        return 2
    cfg = load_config(args.config).detection
    if args.weights:
        cfg = cfg.model_copy(update={"weights": args.weights})
    if args.context:
        out = analyse_context(rec, cfg, args.every, parse_variants(args.vary))
    else:
        out = analyse(rec, cfg, args.every)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
