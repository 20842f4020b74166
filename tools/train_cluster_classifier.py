"""Train the lidar cluster classifier (person / trolley / clutter) on simulator recordings.

Training data: sim03..sim07 only (the test scenarios sim00..sim02 are never read here), and with
``--crowd`` their crowd variants (the same worlds with 42 actors, see ``crowd_scenario``).
Every ``--every``-th sweep of each recording is clustered exactly as the detector does; a
cluster is labelled with the actor class when most of its points belong to one actor, else
clutter; clusters the detector never classifies (a box side over max_footprint_m) are left out.
The network (rugslam.objects.detection.classifier: ``--kind mlp`` on the 29 features, or
``pointnet`` on the features and the cluster's points) is trained with class-weighted
cross-entropy and Adam on one CPU thread within ``--minutes`` (or for ``--epochs``); the class
size priors are the medians of the actors' true sizes (length >= width). Writes the shipped MLP
weights by default.

    python tools/train_cluster_classifier.py                       # simulates what is missing
    python tools/train_cluster_classifier.py --work out/det --crowd out/crowd --cache out/cache \
        --kind pointnet --epochs 69 --min-score 0.95 -o rugslam/objects/detection/weights/cluster_pointnet.pt
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.config import DetectionConfig, load_config
from rugslam.io.weights import save_weights
from rugslam.objects.detection.classifier import (
    CLASS_NAMES,
    DEFAULT_WEIGHTS,
    HIDDEN,
    POINT_WIDTHS,
    build_network,
    build_point_network,
)
from rugslam.objects.detection.clusters import FEATURE_NAMES
from rugslam.objects.detection.ground import make_ground
from rugslam.objects.detection.lidar import cluster_sweep
from rugslam.objects.detection.sim_sweeps import iter_labelled_sweeps
from rugslam.types import SemanticClass

TRAIN_SCENARIOS = ("sim03", "sim04", "sim05", "sim06", "sim07")
CLUTTER = CLASS_NAMES.index("clutter")
_CLASS_INDEX = {int(SemanticClass.PERSON): CLASS_NAMES.index("person"), int(SemanticClass.TROLLEY): 1}


#: The crowd variants: each training scenario's world (same seed, so the same terrain and
#: vegetation) with many more actors closer to the route and no camera (the lidar classifier
#: needs no image, and rendering is most of a sweep's cost; tools/train_camera_detector.py asks
#: for it on). Training-only data.
CROWD_PERSONS, CROWD_TROLLEYS, CROWD_SPREAD_M = 30, 12, (1.0, 20.0)


def crowd_scenario(scenario: str, camera: bool = False):
    """The crowd variant (a Scenario named ``crowdNN``) of a training scenario ``simNN``; with
    ``camera`` its camera stays as the scenario has it (the camera detector's training images)."""
    from rugslam.sim.scenario import load_scenario

    base = load_scenario(scenario)
    actors = base.actors.model_copy(
        update={"persons": CROWD_PERSONS, "trolleys": CROWD_TROLLEYS, "spread_m": CROWD_SPREAD_M}
    )
    if camera:
        return base.model_copy(update={"name": scenario.replace("sim", "crowd"), "actors": actors})
    camera = base.sensors.camera.model_copy(update={"enabled": False})
    sensors = base.sensors.model_copy(update={"camera": camera})
    name = scenario.replace("sim", "crowd")
    return base.model_copy(update={"name": name, "actors": actors, "sensors": sensors})


def ensure_crowd_recording(work: Path, scenario: str, duration: float | None) -> Path:
    """The recording of a training scenario's crowd variant, simulated if it is not there yet."""
    from rugslam.sim.scenario import scenario_yaml

    crowd = crowd_scenario(scenario)
    work.mkdir(parents=True, exist_ok=True)
    source = work / f"{crowd.name}.yaml"
    source.write_text(scenario_yaml(crowd))
    return ensure_recording(work, crowd.name, duration, source)


def ensure_recording(work: Path, scenario: str, duration: float | None, source: Path | None = None) -> Path:
    """The recording folder of a scenario (or of a scenario YAML ``source``), simulated (niced) if missing."""
    out = work / scenario
    if not (out / "ground_truth" / "objects.csv").is_file():
        what = str(source) if source is not None else scenario
        cmd = [sys.executable, "-m", "rugslam.cli", "sim", what, "-o", str(out), "-q"]
        if duration is not None:
            cmd += ["--duration", str(duration)]
        subprocess.run(["nice", "-n", "10", *cmd], check=True)
    return out


@dataclass
class ClusterSet:
    """Training clusters: geometric features, point sets in the box frame, labels, fitted boxes."""

    x: np.ndarray  # (C, F) cluster_features
    points: np.ndarray  # (C, P, 3) float32 cluster_point_sets
    y: np.ndarray  # (C,) index into CLASS_NAMES
    boxes: np.ndarray  # (C, 7) fitted boxes (before the class size prior)

    @staticmethod
    def concat(parts: list[ClusterSet]) -> ClusterSet:
        fields = ("x", "points", "y", "boxes")
        return ClusterSet(*(np.concatenate([getattr(p, f) for p in parts]) for f in fields))


def cluster_dataset(
    recording: Path, cfg: DetectionConfig, every: int, n_points: int, max_sweeps: int | None = None
) -> ClusterSet:
    """Every cluster the detector would classify (box side <= max_footprint_m) of the sampled
    sweeps (of the first ``max_sweeps`` when given)."""
    ground = make_ground(cfg)
    parts = []
    for s in iter_labelled_sweeps(recording, every):
        if max_sweeps is not None and s.index >= max_sweeps:
            break
        sweep = cluster_sweep(s.xyz, ground, cfg)
        cl = sweep.clusters
        if len(cl) == 0:
            continue
        inst = s.instance[sweep.index][sweep.order]
        sem = s.semantic[sweep.index][sweep.order]
        seg = np.repeat(np.arange(len(cl)), cl.counts)
        # the most common actor of each cluster and its share of the cluster's points
        key = seg * 65536 + inst
        uniq, n = np.unique(key, return_counts=True)
        c_of, a_of = uniq // 65536, uniq % 65536
        share = np.zeros(len(cl))
        actor = np.zeros(len(cl), np.int64)
        for c, a, k in zip(c_of, a_of, n, strict=True):  # few (cluster, actor) pairs per sweep
            if a > 0 and k / cl.counts[c] > share[c]:
                share[c], actor[c] = k / cl.counts[c], a
        label = np.full(len(cl), CLUTTER)
        is_actor = share > 0.5
        first_point = np.concatenate([[0], np.cumsum(cl.counts)[:-1]])
        for c in np.flatnonzero(is_actor):
            pts_sem = sem[first_point[c] : first_point[c] + cl.counts[c]][
                inst[first_point[c] : first_point[c] + cl.counts[c]] == actor[c]
            ]
            label[c] = _CLASS_INDEX.get(int(pts_sem[0]), CLUTTER)
        # the detector calls larger clusters clutter without asking: they teach the network nothing
        small = np.flatnonzero(np.max(cl.boxes[:, 4:6], axis=1) <= cfg.max_footprint_m)
        feats = sweep.features(cfg.max_height_m)[small]
        parts.append(ClusterSet(feats, sweep.point_sets(small, n_points), label[small], cl.boxes[small]))
    return ClusterSet.concat(parts)


def cached_dataset(
    recording: Path,
    cfg: DetectionConfig,
    every: int,
    n_points: int,
    cache: Path | None,
    log,
    max_sweeps: int | None = None,
) -> ClusterSet:
    """cluster_dataset of a recording, read from / written to ``cache`` (a folder) when given.

    The file name carries a hash of the detection config that clusters the sweeps (ground and
    clustering settings), so a cache made with other settings is not read back."""
    upto = f"_first{max_sweeps}" if max_sweeps is not None else ""
    settings = hashlib.sha1(cfg.model_dump_json().encode()).hexdigest()[:8]
    name = f"{recording.name}_every{every}_p{n_points}{upto}_{settings}.npz"
    path = cache / name if cache else None
    if path is not None and path.is_file():
        d = np.load(path)
        data = ClusterSet(d["x"], d["points"], d["y"], d["boxes"])
    else:
        data = cluster_dataset(recording, cfg, every, n_points, max_sweeps)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savez(path, x=data.x, points=data.points, y=data.y, boxes=data.boxes)
    log(f"{recording.name}: {len(data.y)} clusters, per class {np.bincount(data.y, minlength=3).tolist()}")
    return data


def class_weights(y: np.ndarray, y_scene: np.ndarray):
    """Per-class loss weights: the square roots of the balanced ones of ``y_scene``, the clusters
    of the ordinary recordings (rare actors still count, but a sweep holds a hundred clutter
    clusters, so a false actor costs more than a missed one), times the ratio of each class's
    share there to its share in ``y``. The crowd variants hold many more actors per sweep than a
    scene does; the ratio keeps the class prior the network learns that of the ordinary scenes,
    so its scores mean the same with or without the crowd's extra examples."""
    import torch

    k = len(CLASS_NAMES)
    scene = np.maximum(np.bincount(y_scene, minlength=k), 1).astype(float)
    every = np.maximum(np.bincount(y, minlength=k), 1).astype(float)
    balanced = np.sqrt(scene.sum() / scene / k)
    prior_ratio = (scene / scene.sum()) / (every / every.sum())
    return torch.tensor(balanced * prior_ratio, dtype=torch.float32)


def train(
    data: ClusterSet,
    scene_y: np.ndarray,
    kind: str,
    minutes: float,
    seed: int,
    log,
    epochs: int | None = None,
) -> tuple[object, dict]:
    """Train the classifier (``kind`` mlp or pointnet) within ``minutes`` of CPU.

    Class-weighted cross-entropy (class_weights, ``scene_y`` the labels of the ordinary
    recordings' clusters), Adam, a cosine learning-rate decay over the
    epochs the budget allows (measured on the first epoch), or over ``epochs`` when given (the
    JSON records the count, so a run can be repeated exactly). The point sets are flipped along
    and across the box at random (a box's heading has no sign). A held-out tenth only reports.
    """
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    x, y = data.x, data.y
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)
    xn = torch.tensor((x - mean) / std, dtype=torch.float32)
    pts = torch.tensor(data.points)
    yt = torch.tensor(y, dtype=torch.int64)
    perm = rng.permutation(len(y))
    val, tr = perm[: len(y) // 10], perm[len(y) // 10 :]
    sees_points = kind == "pointnet"
    net = build_point_network(x.shape[1]) if sees_points else build_network(x.shape[1])

    def forward(idx, flip: bool):
        if not sees_points:
            return net(xn[idx])
        p = pts[idx]
        if flip:  # per cluster, a random sign on the along- and across-box coordinates
            sign = torch.ones(len(idx), 1, 3)
            sign[:, 0, :2] = torch.tensor(rng.choice([-1.0, 1.0], size=(len(idx), 2)), dtype=torch.float32)
            p = p * sign
        return net(xn[idx], p)

    opt = torch.optim.Adam(net.parameters(), lr=2e-3, weight_decay=1e-4)
    loss_fn = torch.nn.CrossEntropyLoss(weight=class_weights(y, scene_y))
    started, epoch, batch, max_epochs = time.process_time(), 0, 256, 200
    planned = epochs if epochs is not None else max_epochs
    lr0 = 2e-3
    while epoch < planned:
        net.train()
        order = torch.tensor(rng.permutation(tr))
        for k in range(0, len(order), batch):
            b = order[k : k + batch]
            opt.zero_grad()
            loss = loss_fn(forward(b, True), yt[b])
            loss.backward()
            opt.step()
        epoch += 1
        if epoch == 1 and epochs is None:  # as many epochs as the budget allows, at this one's cost
            per_epoch = time.process_time() - started
            planned = int(np.clip(minutes * 60 / max(per_epoch, 1e-3), 1, max_epochs))
            log(f"first epoch {per_epoch:.1f} CPU s: {planned} epochs planned")
        for g in opt.param_groups:
            g["lr"] = lr0 * 0.5 * (1 + np.cos(np.pi * epoch / planned))
        if epoch % max(planned // 8, 1) == 0 or epoch == planned:
            net.eval()
            with torch.no_grad():
                prob = torch.softmax(forward(torch.tensor(val), False), 1).numpy()
            log(f"epoch {epoch}: loss {loss.item():.4f}, held out: {held_out_report(prob, y[val])}")
    log(f"{epoch} epochs in {time.process_time() - started:.0f} CPU s")
    return net, {"mean": mean.tolist(), "std": std.tolist(), "epochs": epoch}


def held_out_report(prob: np.ndarray, y: np.ndarray, min_score: float = 0.5) -> str:
    """Recall and precision of each actor class at ``min_score``."""
    parts = []
    for c, name in enumerate(CLASS_NAMES[:-1]):
        said = (prob.argmax(1) == c) & (prob[:, c] >= min_score)
        precision = np.sum(said & (y == c)) / max(said.sum(), 1)
        parts.append(f"{name} recall {np.mean(said[y == c]):.3f} precision {precision:.3f}")
    return ", ".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default="out/det", help="folder of the recordings (simulated if missing)")
    parser.add_argument("--duration", type=float, default=30.0, help="s simulated per scenario (default 30)")
    parser.add_argument("--every", type=int, default=3, help="use every n-th sweep (default 3)")
    parser.add_argument(
        "--crowd", default=None, help="also train on the crowd variants, recorded in this folder"
    )
    parser.add_argument("--crowd-every", type=int, default=2, help="every n-th sweep of a crowd recording")
    parser.add_argument(
        "--crowd-duration", type=float, default=20.0, help="s of each crowd recording used (default 20)"
    )
    parser.add_argument(
        "--kind", choices=("mlp", "pointnet"), default="mlp", help="features only, or points too"
    )
    parser.add_argument("--points", type=int, default=32, help="points per cluster the pointnet sees")
    parser.add_argument("--minutes", type=float, default=2.0, help="training budget, CPU min (default 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--epochs", type=int, default=None, help="train this many epochs (not --minutes)")
    parser.add_argument(
        "--min-score", type=float, default=None,
        help="operating score to record in the JSON (chosen on a held-out scenario: bench_detection "
        "--thresholds); detection.min_score null uses it",
    )  # fmt: skip
    parser.add_argument(
        "--hold-out", default=None, choices=TRAIN_SCENARIOS,
        help="leave this training scenario (and its crowd variant) out, to choose settings on it",
    )  # fmt: skip
    parser.add_argument("--cache", default=None, help="folder of per-recording cluster .npz: read or written")
    parser.add_argument(
        "--config", default=None, help="YAML overrides; its detection section clusters the recordings"
    )
    parser.add_argument(
        "-o", "--output", default=str(DEFAULT_WEIGHTS), help="weights file (.pt; .json beside)"
    )
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)  # 2 shared cores: one thread, and the tiny net gains nothing from more

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    cfg = load_config(args.config).detection
    work = Path(args.work)
    cache = Path(args.cache) if args.cache else None
    started = time.process_time()
    scenarios = [s for s in TRAIN_SCENARIOS if s != args.hold_out]
    parts = [
        cached_dataset(ensure_recording(work, s, args.duration), cfg, args.every, args.points, cache, log)
        for s in scenarios
    ]
    if args.crowd:
        for s in scenarios:
            recording = ensure_crowd_recording(Path(args.crowd), s, args.crowd_duration)
            rate_hz = crowd_scenario(s).sensors.lidar.rate_hz  # a longer recording: its first part
            first = int(round(args.crowd_duration * rate_hz))
            parts.append(cached_dataset(recording, cfg, args.crowd_every, args.points, cache, log, first))
    data = ClusterSet.concat(parts)
    scene_y = np.concatenate([p.y for p in parts[: len(scenarios)]])
    log(f"features: {time.process_time() - started:.0f} CPU s")
    net, norm = train(data, scene_y, args.kind, args.minutes, args.seed, log, args.epochs)
    y, boxes = data.y, data.boxes
    # size priors: the true sizes (length >= width), from the scenarios' actor specs
    from rugslam.sim.scenario import load_scenario

    specs = [load_scenario(s).actors for s in TRAIN_SCENARIOS]
    prior = {
        "person": np.median(
            [sorted(s.person_size_m[:2], reverse=True) + [s.person_size_m[2]] for s in specs], 0
        ),
        "trolley": np.median(
            [sorted(s.trolley_size_m[:2], reverse=True) + [s.trolley_size_m[2]] for s in specs], 0
        ),
    }
    meta = {
        "kind": args.kind,
        **({"min_score": args.min_score} if args.min_score is not None else {}),
        "n_points": args.points if args.kind == "pointnet" else 0,
        "point_widths": list(POINT_WIDTHS) if args.kind == "pointnet" else [],
        "feature_names": list(FEATURE_NAMES),
        "class_names": list(CLASS_NAMES),
        "hidden": HIDDEN,
        **norm,
        "size_prior": {k: [float(v) for v in p] for k, p in prior.items()},
        "trained_on": [*scenarios, *(f"crowd{s[3:]}" for s in scenarios if args.crowd)],
        "sweeps_every": {"training": args.every, "crowd": args.crowd_every if args.crowd else None},
        "cpu_minutes": round((time.process_time() - started) / 60, 2),
        "clusters_per_class": np.bincount(y, minlength=len(CLASS_NAMES)).tolist(),
        "observed_box_median": {
            CLASS_NAMES[c]: np.median(boxes[y == c][:, 4:7], 0).round(3).tolist()
            for c in range(len(CLASS_NAMES))
            if np.any(y == c)
        },
        "config": cfg.model_dump(),
    }
    save_weights(net, meta, args.output)
    log(f"wrote {args.output} and {Path(args.output).with_suffix('.json')}")
    print(json.dumps({"clusters": len(y), "epochs": norm["epochs"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
