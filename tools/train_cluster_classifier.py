"""Train the lidar cluster classifier (person / trolley / clutter) on simulator recordings.

Training data: sim03..sim07 only (the test scenarios sim00..sim02 are never read here).
Every ``--every``-th sweep of each recording is clustered exactly as the detector does; a
cluster is labelled with the actor class when most of its points belong to one actor, else
clutter. The network (rugslam.objects.detection.classifier) is trained with class-balanced
cross-entropy and Adam on one CPU thread within ``--minutes``; the class size priors are
the medians of the actors' true sizes (length >= width). Writes the shipped weights by default.

    python tools/train_cluster_classifier.py                       # simulates what is missing
    python tools/train_cluster_classifier.py --work out/det --cache out/det/train_features.npz
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rugslam.config import DetectionConfig
from rugslam.io.weights import save_weights
from rugslam.objects.detection.classifier import (
    CLASS_NAMES,
    DEFAULT_WEIGHTS,
    HIDDEN,
    build_network,
)
from rugslam.objects.detection.clusters import FEATURE_NAMES
from rugslam.objects.detection.ground import make_ground
from rugslam.objects.detection.lidar import cluster_sweep
from rugslam.objects.detection.sim_sweeps import iter_labelled_sweeps
from rugslam.types import SemanticClass

TRAIN_SCENARIOS = ("sim03", "sim04", "sim05", "sim06", "sim07")
CLUTTER = CLASS_NAMES.index("clutter")
_CLASS_INDEX = {int(SemanticClass.PERSON): CLASS_NAMES.index("person"), int(SemanticClass.TROLLEY): 1}


def ensure_recording(work: Path, scenario: str, duration: float | None) -> Path:
    """The recording folder of a scenario, simulated (niced) if it is not there yet."""
    out = work / scenario
    if not (out / "ground_truth" / "objects.csv").is_file():
        cmd = [sys.executable, "-m", "rugslam.cli", "sim", scenario, "-o", str(out), "-q"]
        if duration is not None:
            cmd += ["--duration", str(duration)]
        subprocess.run(["nice", "-n", "10", *cmd], check=True)
    return out


def cluster_dataset(recording: Path, cfg: DetectionConfig, every: int) -> tuple[np.ndarray, ...]:
    """Features (C, F), labels (C,) and fitted boxes (C, 7) of every cluster of the sampled sweeps."""
    ground = make_ground(cfg)
    feats, labels, boxes = [], [], []
    for s in iter_labelled_sweeps(recording, every):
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
        feats.append(sweep.features(cfg.max_height_m))
        labels.append(label)
        boxes.append(cl.boxes)
    return np.concatenate(feats), np.concatenate(labels), np.concatenate(boxes)


def train(x: np.ndarray, y: np.ndarray, minutes: float, seed: int, log) -> tuple[object, dict]:
    """Train the MLP within ``minutes`` of CPU; returns the network and its normalisation.

    Class weights are the square root of the balanced ones: rare actors still count, but a
    sweep holds a hundred clutter clusters, so a false actor costs more than a missed one.
    The learning rate decays (cosine) over the epochs the budget allows.
    """
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)
    xn = torch.tensor((x - mean) / std, dtype=torch.float32)
    yt = torch.tensor(y, dtype=torch.int64)
    counts = np.bincount(y, minlength=len(CLASS_NAMES)).astype(float)
    weight = torch.tensor(
        np.sqrt(counts.sum() / np.maximum(counts, 1) / len(CLASS_NAMES)), dtype=torch.float32
    )
    # a held-out tenth, only to report how training goes
    perm = rng.permutation(len(y))
    val, tr = perm[: len(y) // 10], perm[len(y) // 10 :]
    net = build_network(x.shape[1])
    opt = torch.optim.Adam(net.parameters(), lr=2e-3, weight_decay=1e-4)
    loss_fn = torch.nn.CrossEntropyLoss(weight=weight)
    started, epoch, batch, max_epochs = time.process_time(), 0, 256, 200
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max_epochs)
    while epoch < max_epochs and time.process_time() - started < minutes * 60:
        net.train()
        order = torch.tensor(rng.permutation(tr))
        for k in range(0, len(order), batch):
            b = order[k : k + batch]
            opt.zero_grad()
            loss = loss_fn(net(xn[b]), yt[b])
            loss.backward()
            opt.step()
        sched.step()
        epoch += 1
        if epoch % 25 == 0:
            net.eval()
            with torch.no_grad():
                prob = torch.softmax(net(xn[val]), 1).numpy()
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
    parser.add_argument("--minutes", type=float, default=2.0, help="training budget, CPU min (default 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache", default=None, help="features .npz: read if present, else written")
    parser.add_argument(
        "-o", "--output", default=str(DEFAULT_WEIGHTS), help="weights file (.pt; .json beside)"
    )
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)  # 2 shared cores: one thread, and the tiny net gains nothing from more

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    cfg = DetectionConfig()
    work = Path(args.work)
    started = time.process_time()
    if args.cache and Path(args.cache).is_file():
        data = np.load(args.cache)
        x, y, boxes = data["x"], data["y"], data["boxes"]
    else:
        parts = []
        for scenario in TRAIN_SCENARIOS:
            recording = ensure_recording(work, scenario, args.duration)
            f, y, b = cluster_dataset(recording, cfg, args.every)
            per_class = np.bincount(y, minlength=len(CLASS_NAMES)).tolist()
            log(f"{scenario}: {len(y)} clusters, per class {per_class}")
            parts.append((f, y, b))
        x, y, boxes = (np.concatenate([p[k] for p in parts]) for k in range(3))
        if args.cache:
            np.savez(args.cache, x=x, y=y, boxes=boxes)
    log(f"features: {time.process_time() - started:.0f} CPU s")
    net, norm = train(x, y, args.minutes, args.seed, log)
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
        "feature_names": list(FEATURE_NAMES),
        "class_names": list(CLASS_NAMES),
        "hidden": HIDDEN,
        **norm,
        "size_prior": {k: [float(v) for v in p] for k, p in prior.items()},
        "trained_on": list(TRAIN_SCENARIOS),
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
