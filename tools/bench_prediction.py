"""Trajectory prediction benchmarks: ETH/UCY leave-one-out, and inference speed.

    python tools/bench_prediction.py eth [--minutes-per-scene 3] [--out out/bench_prediction]
    python tools/bench_prediction.py speed [--tracks 20] [--memory 5000]

``eth``: the standard protocol (observe 8, predict 12 at 2.5 Hz): for each test scene, train
on the train/val files of every other scene, test on the scene's all_data file(s); prints a
markdown table per scene and the average next to the published anchors of data/README.md.
``speed``: wall time of one batched ``Predictor.predict`` call for N tracks (MANTRA candidates
+ Kalman selection), on one CPU thread, for the ETH shape and the 10 Hz 2 s / 4 s shape.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from rugslam.config import PredictionConfig
from rugslam.eval.prediction import evaluate
from rugslam.objects.prediction.data import load_windows
from rugslam.objects.prediction.io import save_model
from rugslam.objects.prediction.mantra import Mantra, MantraSpec
from rugslam.objects.prediction.predictor import ModelCard, PredictionModel, Predictor
from rugslam.objects.prediction.train import train

ETH_UCY = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "eth_ucy"
SCENES = {
    "eth": ["biwi_eth"],
    "hotel": ["biwi_hotel"],
    "univ": ["students001", "students003"],
    "zara1": ["crowds_zara01"],
    "zara2": ["crowds_zara02"],
}
ALL_NAMES = [
    "biwi_eth",
    "biwi_hotel",
    "students001",
    "students003",
    "crowds_zara01",
    "crowds_zara02",
    "crowds_zara03",
    "uni_examples",
]
# data/README.md: published ADE/FDE (m) on this protocol.
ANCHORS = {
    "constant velocity (published)": {
        "eth": (0.995, 2.234),
        "hotel": (0.323, 0.617),
        "univ": (0.524, 1.165),
        "zara1": (0.431, 0.960),
        "zara2": (0.326, 0.728),
        "average": (0.520, 1.141),
    },
    "Social-GAN best-of-20 (published)": {
        "eth": (0.71, 1.29),
        "hotel": (0.48, 1.02),
        "univ": (0.56, 1.18),
        "zara1": (0.34, 0.69),
        "zara2": (0.31, 0.64),
        "average": (0.48, 0.96),
    },
    "MANTRA best-of-20 (published)": {"average": (0.32, 0.65)},
}
PAST, FUTURE, HZ = 8, 12, 2.5


def split(scene: str) -> tuple[list[Path], list[Path]]:
    """(train files, test files) of one leave-one-out split."""
    held = SCENES[scene]
    train_files = [ETH_UCY / s / f"{n}_{s}.txt" for n in ALL_NAMES if n not in held for s in ("train", "val")]
    return train_files, [ETH_UCY / "all_data" / f"{n}.txt" for n in held]


def bench_eth(args: argparse.Namespace) -> None:
    torch.set_num_threads(1)
    cfg = PredictionConfig(past_steps=PAST, future_steps=FUTURE, hz=HZ)
    results: dict[str, dict[str, tuple[float, float]]] = {}
    for scene in args.scenes:
        train_files, test_files = split(scene)
        windows = load_windows(train_files, PAST, FUTURE)
        start = time.monotonic()
        model = train(windows, HZ, cfg, seed=args.seed, max_minutes=args.minutes_per_scene, progress=_log)
        minutes = (time.monotonic() - start) / 60
        save_model(model, args.out / f"model_{scene}")
        report = evaluate(
            Predictor(model, num_candidates=cfg.num_candidates),
            load_windows(test_files, PAST, FUTURE),
            (5, 20),
            cfg.lsf_degree,
        )
        print(
            f"\n### {scene}: {len(windows)} training windows, {minutes:.1f} min training, "
            f"{len(model.net.memory)} memories, {len(report.windows)} test windows\n"
        )
        print(report.table(), flush=True)
        end = report.horizons[-1][0]
        results[scene] = {m.name: (m.ade[end], m.fde[end]) for m in report.methods}
    (args.out / "eth_ucy.json").write_text(json.dumps(results, indent=2) + "\n")
    print(summary(results))


def summary(results: dict[str, dict[str, tuple[float, float]]]) -> str:
    """Markdown: ADE/FDE at 4.8 s per scene and on average, ours then the published anchors."""
    scenes = list(results)
    methods = list(next(iter(results.values())))
    head = "| method | " + " | ".join(scenes) + " | average |"
    lines = [
        "\n### ETH/UCY leave-one-out, ADE/FDE (m) at 4.8 s\n",
        head,
        "|---|" + "---|" * (len(scenes) + 1),
    ]
    for m in methods:
        vals = [results[s][m] for s in scenes]
        avg = np.mean(vals, axis=0)
        lines.append(
            f"| {m} | " + " | ".join(f"{a:.3f}/{f:.3f}" for a, f in vals) + f" | {avg[0]:.3f}/{avg[1]:.3f} |"
        )
    for name, table in ANCHORS.items():
        cells = [f"{table[s][0]:.2f}/{table[s][1]:.2f}" if s in table else "" for s in [*scenes, "average"]]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def bench_speed(args: argparse.Namespace) -> None:
    """Inference speed does not depend on the trained values, so random weights and memory serve."""
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    print("| shape (past/future, Hz) | tracks | memories | K | median ms per call | p90 ms |")
    print("|---|---|---|---|---|---|")
    for past, future, hz in ((8, 12, 2.5), (20, 40, 10.0)):
        spec = MantraSpec(2, past, future)
        net = Mantra(spec)
        net.memory.write(
            torch.randn(args.memory, spec.feature_size), torch.randn(args.memory, spec.feature_size)
        )
        predictor = Predictor(PredictionModel(net, ModelCard(spec, hz, True, 0.5, 0.05)))
        histories = [np.cumsum(rng.normal(0, 0.3, (past, 2)), axis=0) for _ in range(args.tracks)]
        for _ in range(5):  # warm up
            predictor.predict(histories)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            predictor.predict(histories)
            times.append(1e3 * (time.perf_counter() - t0))
        print(
            f"| {past}/{future}, {hz:g} Hz | {args.tracks} | {args.memory} | {predictor.num_candidates} | "
            f"{np.median(times):.2f} | {np.percentile(times, 90):.2f} |"
        )


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="what", required=True)
    eth = sub.add_parser("eth", help="ETH/UCY leave-one-out table")
    eth.add_argument("--minutes-per-scene", type=float, default=3.0, help="training budget per split, min")
    eth.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    eth.add_argument("--seed", type=int, default=0)
    eth.add_argument("--out", type=Path, default=Path("out/bench_prediction"), help="models and JSON go here")
    eth.set_defaults(func=bench_eth)
    speed = sub.add_parser("speed", help="inference time of one batched call")
    speed.add_argument("--tracks", type=int, default=20)
    speed.add_argument("--memory", type=int, default=5000, help="memories in the model")
    speed.add_argument("--repeats", type=int, default=200)
    speed.set_defaults(func=bench_speed)
    args = parser.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
