"""Train the prediction model shipped with the package: MANTRA on the simulator's sim03..sim07.

    python tools/train_shipped_prediction.py [--minutes 6] [--cpu] [--data out/sim_trajectories]
    python tools/train_shipped_prediction.py --check   # the shipped model on straight walks, no training
    python tools/train_shipped_prediction.py --from-runs /tmp/data/det_train/sim0[3-7] [--minutes 8 --cpu]

Training data: the actors' true 3D trajectories of sim03..sim07 at 10 Hz (written first by
``rugslam.sim.trajectories`` where the folder lacks them; the test scenarios sim00..sim02
are never read here), windows of 2 s past and 4 s future, the shape ``rugslam map`` predicts
(``PredictionConfig``: past_steps 20, future_steps 40, hz 10). Settings: the defaults of
``PredictionConfig`` with the fully connected network and the displacement loss (what
measured best on KITTI, ``tools/bench_prediction.py kitti``). The budget is wall time, or
CPU time of this process with ``--cpu``; one torch thread. Writes
``rugslam/objects/prediction/models/sim_mantra`` (tensors + JSON) by default, and refuses a
model over ``--max-mb``.

``--from-runs SIM...`` trains on rugslam's own runs instead (``run_windows``): the whole
pipeline with the default config runs over each training recording (``rugslam sim`` folders of
sim03..sim07; a test scenario is refused), its predictor's inputs are cached in ``--runs-cache``
(NAME.npz, reused), and each history of a track matched to a true object is paired with that
object's true future; ``--held-out`` of the run tracks (whole tracks) choose stage 1's epoch and
fit the selection blend. ``--with-paths`` adds the exact simulator paths to the training set
(``--run-repeat`` weighs the run windows against them).

``--check`` scores the model in ``--out`` on straight walks (24 headings per speed, 2 s seen,
4 s predicted, up a 5 % slope), whose true future is the constant-velocity line: the numbers
the bounds of tests/test_prediction_shipped.py come from.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from rugslam.config import PredictionConfig
from rugslam.objects.prediction.data import Windows, load_windows
from rugslam.objects.prediction.io import SHIPPED_MODEL, load_model, save_model
from rugslam.objects.prediction.predictor import Predictor
from rugslam.objects.prediction.run_windows import RunInputs, record_run, run_windows
from rugslam.objects.prediction.train import split_tracks, train
from rugslam.sim.scenario import load_scenario
from rugslam.sim.trajectories import write_trajectories

TRAIN_SCENARIOS = [f"sim{i:02d}" for i in range(3, 8)]
#: The settings of the shipped model (beside PredictionConfig's defaults).
SHIPPED_SETTINGS = {"network": "mlp", "loss": "displacement", "alone_loss_weight": 1.0, "stage1_epochs": 400}


def check_walks(folder: Path) -> None:
    """Print the model's worst mean and 4 s errors (m) over straight walks, per speed."""
    cfg = PredictionConfig(**SHIPPED_SETTINGS)
    predictor = Predictor.for_model(load_model(folder), cfg)
    headings = np.arange(24) * (2 * np.pi / 24)
    t = (np.arange(cfg.past_steps + cfg.future_steps) - (cfg.past_steps - 1)) / cfg.hz
    # m/s: a slow walk, the simulator's median, a brisk walk (its 75th percentile), faster than it has
    for speed in (0.6, 0.9, 1.2, 1.8):
        walks = np.array([
            np.array([12.0, -4.0, 0.9]) + speed * t[:, None] * np.array([np.cos(h), np.sin(h), 0.05])
            for h in headings
        ])
        past, future = walks[:, : cfg.past_steps], walks[:, cfg.past_steps :]
        made = predictor.predict(list(past), list(range(len(walks))), k=1)
        err = np.linalg.norm(made.selected - future, axis=-1)
        print(
            f"{speed:.1f} m/s, {len(walks)} headings: mean error max {err.mean(axis=1).max():.3f} m, "
            f"error at {cfg.future_steps / cfg.hz:g} s max {err[:, -1].max():.3f} m "
            "(constant velocity and the Kalman filter: 0)"
        )


def run_windows_of(sims: list[Path], cache: Path, cfg: PredictionConfig) -> Windows:
    """Windows of rugslam's own runs of ``sims`` (recorded once into ``cache``), concatenated."""
    parts = []
    cache.mkdir(parents=True, exist_ok=True)
    for source, sim in enumerate(sims):
        name = load_scenario(sim / "ground_truth" / "scenario.yaml").name
        if name not in TRAIN_SCENARIOS:
            sys.exit(f"{sim}: scenario {name} is not a training scenario ({', '.join(TRAIN_SCENARIOS)})")
        path = cache / f"{sim.name}.npz"
        if not path.is_file():
            start = time.process_time()
            record_run(sim / "bag").save(path)
            print(f"{sim}: recorded in {(time.process_time() - start) / 60:.1f} CPU min", file=sys.stderr)
        part = run_windows(RunInputs.load(path), sim, cfg.past_steps, cfg.future_steps, source)
        print(f"{sim}: {len(part)} windows of {len(np.unique(part.track_id))} tracks", file=sys.stderr)
        parts.append(part)
    return concat_windows(parts)


def concat_windows(parts: list[Windows]) -> Windows:
    """Windows of several sets as one, sources renumbered in order."""
    offsets = np.cumsum([0] + [len(p.sources) for p in parts])
    return Windows(
        np.concatenate([p.past for p in parts]),
        np.concatenate([p.future for p in parts]),
        np.concatenate([p.track_id for p in parts]),
        np.concatenate([p.frame for p in parts]),
        np.concatenate([p.source + o for p, o in zip(parts, offsets, strict=False)]),
        [s for p in parts for s in p.sources],
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--minutes", type=float, default=6.0, help="training budget, min")
    parser.add_argument("--cpu", action="store_true", help="the budget is CPU time, not wall time")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data", type=Path, default=Path("out/sim_trajectories"), help="trajectory files")
    parser.add_argument("-o", "--out", type=Path, default=SHIPPED_MODEL, help="model folder to write")
    parser.add_argument("--max-mb", type=float, default=4.0, help="largest model written, MB")
    parser.add_argument("--check", action="store_true", help="score the model in --out on walks, no training")
    add = parser.add_argument
    add("--from-runs", type=Path, nargs="+", help="training sim folders: train on rugslam's own runs of them")
    add("--runs-cache", type=Path, default=Path("out/prediction_runs"), help="recorded predictor inputs")
    add("--with-paths", action="store_true", help="with --from-runs: add the exact simulator paths too")
    add("--record-only", action="store_true", help="with --from-runs: record the runs, train nothing")
    add("--held-out", type=float, default=0.25, help="with --from-runs: share of run tracks held out")
    add("--run-repeat", type=int, default=1, help="with --from-runs: times each run window is trained on")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.check:
        check_walks(args.out)
        return
    cfg = PredictionConfig(**SHIPPED_SETTINGS)
    parts, validation, data = [], None, "+".join(TRAIN_SCENARIOS)
    if args.from_runs:
        runs = run_windows_of(args.from_runs, args.runs_cache, cfg)
        if args.record_only:
            return
        # the epoch kept and the selection blend are chosen on held-out tracks of the runs: what
        # the model will be fed, never the exact paths
        runs, validation = split_tracks(runs, args.held_out, np.random.default_rng(args.seed))
        parts += [runs] * args.run_repeat
        data = "runs of " + "+".join(p.name for p in args.from_runs)
    if not args.from_runs or args.with_paths:
        for name in TRAIN_SCENARIOS:
            if not (args.data / f"{name}.txt").is_file():
                write_trajectories(load_scenario(name), args.data / f"{name}.txt")
        files = [args.data / f"{n}.txt" for n in TRAIN_SCENARIOS]
        parts.append(load_windows(files, cfg.past_steps, cfg.future_steps))
        data += " and paths of " + "+".join(TRAIN_SCENARIOS) if args.from_runs else ""
    windows = concat_windows(parts)
    clock = time.process_time if args.cpu else time.monotonic
    start = clock()
    log = lambda m: print(m, file=sys.stderr)  # noqa: E731
    model = train(windows, cfg.hz, cfg, args.seed, args.minutes, log, validation=validation, clock=clock)
    model.card.training["budget"] = f"{args.minutes:g} min {'CPU' if args.cpu else 'wall'} time, 1 thread"
    model.card.training["data"] = data
    used = (clock() - start) / 60
    tmp = save_model(model, args.out.with_name(args.out.name + ".new"))
    mb = sum(f.stat().st_size for f in tmp.iterdir()) / 1e6
    if mb > args.max_mb:
        sys.exit(f"the model is {mb:.1f} MB, over --max-mb {args.max_mb:g}; left at {tmp}")
    save_model(model, args.out)
    for f in tmp.iterdir():
        f.unlink()
    tmp.rmdir()
    print(
        f"{args.out}: {len(windows)} windows, {len(model.net.memory)} memories, {mb:.2f} MB, {used:.1f} min"
    )


if __name__ == "__main__":
    main()
