"""Trajectory prediction benchmarks: ETH/UCY leave-one-out, the simulator, and inference speed.

    python tools/bench_prediction.py eth [--minutes 3] [--out out/bench_prediction]
    python tools/bench_prediction.py sim [--minutes 5] [--past 20 --future 40] [--model shipped]
    python tools/bench_prediction.py kitti [--minutes 8] [--cpu] [--folds 4] [--jobs 4] [--online]
    python tools/bench_prediction.py speed [--tracks 20] [--memory 5000]
    python tools/bench_prediction.py runs SIM... [--model shipped DIR ...] [--cache out/prediction_runs]

``eth``: the standard protocol (observe 8, predict 12 at 2.5 Hz): for each test scene, train
on the train files of every other scene, fit the selection on their val files, test on the
scene's all_data file(s); prints a markdown table per scene and the average next to the
published anchors of data/README.md.
``sim``: train on the actors' true 3D trajectories of sim03..sim07 (10 Hz; the selection is
fitted on held-out training tracks), test on sim00..sim02, one column per test scenario;
2 s past and 4 s future by default, the shape of the held-out real set. The trajectories are
written first (``tools/sim_trajectories.py``) if the folder lacks them.
``kitti``: cross-validation over the 16 KITTI drives of MANTRA's training split (observe 20,
predict 40 at 10 Hz): the drives are dealt into folds of about equal window counts; each fold is
tested by a model trained on the other folds' drives (its selection fitted on tracks held out of
those drives), so nothing is chosen on the drives it is scored on. Prints the table of every
fold and the pooled one (every held-out window once), at every second up to 4 s, K = 1, 5, 20,
beside the Kalman filter, LSF and constant velocity, and MANTRA's published test-drive anchors.
The best-of-K rows score the predictor's K candidates: with ``prediction.candidate_spread`` (the
default) the K=1 future and memories spread by end point (``spread.py``), else the paper's K most
similar memories (``--config`` with ``prediction: {candidate_spread: false}``).
With ``--online`` each fold is scored a second time with the memory written as the test drives
play: a track's window enters the memory (if the controller picks it) once its future is past.
``runs``: the predictors inside ``rugslam map``: the whole pipeline runs once over each simulator
folder's bag (``run_windows.record_run``, defaults; its predictor inputs cached in ``--cache``),
then each predictor (the Kalman filter alone, ``prediction.model_dir: null``, at the config's and
each ``--kf-accel`` noise; each ``--model``, and with ``--online`` each again with its memory
written from the run's finished tracks, ``prediction.online_memory``)
predicts every sweep's tracks from those inputs exactly as the run's ``TrackFutures`` asks, and
its futures are scored as ``rugslam eval run`` scores futures.csv (ADE / FDE in x-y against the
matched objects' true futures). The inputs do not depend on the predictor, so this is the run's
futures.csv with that predictor, without running the pipeline once per predictor.
With ``--reuse`` (``eth``, ``kitti``) a model already in ``--out`` (``model_NAME``) is scored
instead of trained again, so a change of what happens after training (the selection, best-of-K's
spread) costs seconds; a model saved before the spread existed gets it fitted on the held-out
tracks its training used (the validation files, or the seed's held-out share of the training
tracks, as ``train`` draws them), and is saved again with it.
``speed``: wall time of one batched ``Predictor.predict`` call for N tracks (MANTRA candidates
+ Kalman selection), on one CPU thread, for the ETH shape and the 10 Hz 2 s / 4 s shape.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np
import torch

from rugslam.config import PredictionConfig, load_config
from rugslam.eval.prediction import (
    MethodScores,
    PredictionReport,
    ade_fde,
    best_of_k,
    displacement,
    evaluate,
    horizons,
)
from rugslam.objects.prediction.data import TrajectoryDataError, Windows, load_windows
from rugslam.objects.prediction.io import load_model, load_shipped_model, save_model
from rugslam.objects.prediction.mantra import Mantra, MantraSpec
from rugslam.objects.prediction.online import predict_online
from rugslam.objects.prediction.predictor import ModelCard, PredictionModel, Predictor
from rugslam.objects.prediction.train import fit_spread, split_tracks, train
from rugslam.sim.scenario import load_scenario
from rugslam.sim.trajectories import write_trajectories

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
SIM_TRAIN = [f"sim{i:02d}" for i in range(3, 8)]
SIM_TEST = ["sim00", "sim01", "sim02"]
SIM_HZ = 10.0
KITTI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti_trajectories" / "train"
KITTI_PAST, KITTI_FUTURE, KITTI_HZ = 20, 40, 10.0
# data/README.md: MANTRA's published ADE/FDE (m) at 4 s on the 8 held-out KITTI test drives (with a map).
KITTI_ANCHORS = {
    "MANTRA best-of-5 (published, test drives)": (0.94, 2.48),
    "MANTRA K=1 (published)": (1.78, 4.83),
}


def split(scene: str) -> tuple[list[Path], list[Path]]:
    """(train, validation, test) files of one leave-one-out split."""
    held = SCENES[scene]
    train_files, val_files = (
        [ETH_UCY / s / f"{n}_{s}.txt" for n in ALL_NAMES if n not in held] for s in ("train", "val")
    )
    return train_files, val_files, [ETH_UCY / "all_data" / f"{n}.txt" for n in held]


def bench_eth(args: argparse.Namespace) -> None:
    torch.set_num_threads(1)
    cfg = PredictionConfig(past_steps=PAST, future_steps=FUTURE, hz=HZ)
    results: dict[str, dict[str, tuple[float, float]]] = {}
    for scene in args.scenes:
        train_files, val_files, test_files = split(scene)
        windows = load_windows(train_files, PAST, FUTURE)
        validation = load_windows(val_files, PAST, FUTURE)
        results[scene] = train_and_score(
            scene, windows, test_files, cfg, args, validation=validation, best_of=(5, 20)
        )
    (args.out / "eth_ucy.json").write_text(json.dumps(results, indent=2) + "\n")
    print(summary(results, "ETH/UCY leave-one-out, ADE/FDE (m) at 4.8 s", ANCHORS))


def train_and_score(
    name: str,
    windows: Windows,
    test_files: list[Path],
    cfg: PredictionConfig,
    args: argparse.Namespace,
    validation: Windows | None = None,
    best_of: tuple[int, ...] = (5,),
) -> dict[str, tuple[float, float]]:
    """Train on ``windows``, save the model, print the test table; ADE/FDE at the end per method."""
    model, minutes = trained(args, name, windows, cfg, validation)
    predictor = Predictor.for_model(model, cfg)
    test = load_windows(test_files, cfg.past_steps, cfg.future_steps)
    report = evaluate(predictor, test, best_of, cfg.lsf_degree)
    print(
        f"\n### {name}: {len(windows)} training windows, {minutes:.1f} min training, "
        f"{len(model.net.memory)} memories, selection {predictor.selection}, {predictor.spread}, "
        f"{len(report.windows)} test windows\n"
    )
    print(report.table(), flush=True)
    end = report.horizons[-1][0]
    return {m.name: (m.ade[end], m.fde[end]) for m in report.methods}


def trained(
    args: argparse.Namespace,
    name: str,
    windows: Windows,
    cfg: PredictionConfig,
    validation: Windows | None = None,
    clock=time.monotonic,
) -> tuple[PredictionModel, float]:
    """The model of ``model_NAME`` in ``--out``: trained on ``windows`` and saved, or with
    ``--reuse`` the one saved there (see the module docstring); and its training minutes."""
    folder = args.out / f"model_{name}"
    if not (args.reuse and folder.is_dir()):
        start = clock()
        model = train(windows, cfg.hz, cfg, args.seed, args.minutes, _log, validation, clock=clock)
        minutes = (clock() - start) / 60
        save_model(model, folder)
        return model, minutes
    model = load_model(folder)
    log = model.card.training
    if cfg.candidate_spread and "spread_ade_fde_m" not in log:
        if validation is None:  # the held-out share train() drew first from the seed's generator
            _, validation = split_tracks(windows, cfg.validation_fraction, np.random.default_rng(args.seed))
        model.card.spread, spread_log = fit_spread(model, validation, cfg)
        log.update(spread_log)
        save_model(model, folder)
    _log(f"{folder}: reused, spread {model.card.spread}")
    return model, (log["stage1_s"] + log["stage2_s"]) / 60


def bench_sim(args: argparse.Namespace) -> None:
    torch.set_num_threads(1)
    cfg = PredictionConfig(past_steps=args.past, future_steps=args.future, hz=SIM_HZ)
    missing = [n for n in [*SIM_TRAIN, *SIM_TEST] if not (args.data / f"{n}.txt").is_file()]
    for name in missing:
        write_trajectories(load_scenario(name), args.data / f"{name}.txt")
    results: dict[str, dict[str, tuple[float, float]]] = {}
    start = time.monotonic()
    if args.model is not None:  # a trained model (e.g. the shipped one), scored as it is
        model = load_shipped_model() if args.model == "shipped" else load_model(args.model)
        if model.card.spec.past_steps != args.past or model.card.spec.future_steps != args.future:
            raise SystemExit(f"{args.model}: a model of other --past/--future")
    else:
        windows = load_windows([args.data / f"{n}.txt" for n in SIM_TRAIN], args.past, args.future)
        model = train(windows, SIM_HZ, cfg, args.seed, args.minutes, _log)
        save_model(model, args.out / "model_sim")
    predictor = Predictor.for_model(model, cfg)
    print(
        f"\n### simulator: train {'+'.join(SIM_TRAIN)} ({model.card.training['windows']} windows, "
        f"{(time.monotonic() - start) / 60:.1f} min here), {len(model.net.memory)} memories, "
        f"selection {predictor.selection}\n"
    )
    for name in SIM_TEST:
        report = evaluate(predictor, load_windows([args.data / f"{name}.txt"], args.past, args.future))
        print(f"\n#### {name}: {len(report.windows)} windows\n\n{report.table()}", flush=True)
        end = report.horizons[-1][0]
        results[name] = {m.name: (m.ade[end], m.fde[end]) for m in report.methods}
    (args.out / "sim.json").write_text(json.dumps(results, indent=2) + "\n")
    horizon = f"{args.future / SIM_HZ:g} s"
    print(summary(results, f"Simulator, {args.past / SIM_HZ:g} s past, ADE/FDE (m) at {horizon}", {}))
    for name, scores in results.items():
        ours, kf = scores["rugslam (K=1)"], scores["Kalman filter"]
        ade, fde = (100 * (o / k - 1) for o, k in zip(ours, kf, strict=True))
        print(f"{name}: rugslam vs KF ADE {ade:+.1f} %, FDE {fde:+.1f} %")


def kitti_folds(files: list[Path], n_folds: int) -> list[list[Path]]:
    """Drives dealt into ``n_folds`` folds of about equal window counts (largest drive first,
    each to the fold with fewest windows so far); drives without a whole window are left out."""
    counts = {}
    for f in files:
        try:
            counts[f] = len(load_windows([f], KITTI_PAST, KITTI_FUTURE))
        except TrajectoryDataError:
            continue  # a drive whose tracks are all shorter than 6 s scores nothing
    folds: list[list[Path]] = [[] for _ in range(n_folds)]
    sizes = [0] * n_folds
    for f in sorted(counts, key=lambda f: (-counts[f], f.name)):
        i = int(np.argmin(sizes))
        folds[i].append(f)
        sizes[i] += counts[f]
    return [sorted(fold) for fold in folds]


def evaluate_online(
    predictor: Predictor, windows: Windows, best_of: tuple[int, ...], lsf_degree: int
) -> PredictionReport:
    """``evaluate``'s table with rugslam's and MANTRA's rows from predictions made while the
    memory is written online (``online.predict_online``); the baselines' rows do not change.
    The predictor's memory keeps what was written."""
    offline = evaluate(predictor, windows, best_of, lsf_degree)
    out = predict_online(predictor, windows, max((predictor.num_candidates, *best_of)))
    hs = horizons(windows.future.shape[1], predictor.hz)
    dist = displacement(out.selected, windows.future)
    cand = displacement(out.candidates, windows.future[:, None])

    def scores(name: str, d: np.ndarray) -> MethodScores:
        m = MethodScores(name)
        for label, steps in hs:
            m.ade[label], m.fde[label] = (best_of_k if d.ndim == 3 else ade_fde)(d, steps)
        return m

    learned = [scores("rugslam (K=1)", dist)] + [scores(f"MANTRA best-of-{k}", cand[:, :k]) for k in best_of]
    methods = learned + [m for m in offline.methods if not m.name.startswith(("rugslam", "MANTRA"))]
    return PredictionReport(hs, methods, windows, out.selected, out.candidates, out.from_kf)


def pooled(reports: list[PredictionReport]) -> dict[str, dict[str, tuple[float, float]]]:
    """Method -> horizon -> (ADE, FDE) over every window of every report (window-weighted means)."""
    n = np.array([len(r.windows) for r in reports], float)
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for m, method in enumerate(reports[0].methods):
        out[method.name] = {
            h: (
                float(np.dot(n, [r.methods[m].ade[h] for r in reports]) / n.sum()),
                float(np.dot(n, [r.methods[m].fde[h] for r in reports]) / n.sum()),
            )
            for h, _ in reports[0].horizons
        }
    return out


def pooled_table(scores: dict[str, dict[str, tuple[float, float]]], anchors: dict) -> str:
    """Markdown: ADE/FDE per horizon per method, then the anchors at the last horizon."""
    labels = list(next(iter(scores.values())))
    lines = [
        "| method | " + " | ".join(f"ADE/FDE {h}" for h in labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    for name, row in scores.items():
        lines.append(f"| {name} | " + " | ".join(f"{a:.3f}/{f:.3f}" for a, f in row.values()) + " |")
    for name, (a, f) in anchors.items():
        lines.append(f"| {name} | " + " | " * (len(labels) - 1) + f"{a:.2f}/{f:.2f} |")
    return "\n".join(lines)


def kitti_fold(args: argparse.Namespace, cfg: PredictionConfig, folds: list[list[Path]], i: int) -> dict:
    """Train on every fold but ``i``, score fold ``i`` (offline, and online with ``--online``)."""
    torch.set_num_threads(1)
    train_files = [f for j, fold in enumerate(folds) if j != i for f in fold]
    windows = load_windows(train_files, KITTI_PAST, KITTI_FUTURE)
    test = load_windows(folds[i], KITTI_PAST, KITTI_FUTURE)
    clock = time.process_time if args.cpu else time.monotonic
    model, minutes = trained(args, f"kitti_fold{i}", windows, cfg, clock=clock)
    predictor = Predictor.for_model(model, cfg)
    names = " ".join(f.stem.removeprefix("drive_") for f in folds[i])
    out = {
        "report": evaluate(predictor, test, (5, 20), cfg.lsf_degree),
        "minutes": minutes,
        "head": f"fold {i}: test drives {names} ({len(test)} windows), train {len(windows)} windows, "
        f"{minutes:.1f} min {'CPU' if args.cpu else 'wall'}, {len(model.net.memory)} memories, "
        f"selection {predictor.selection}, {predictor.spread}",
    }
    if args.online:
        out["online"] = evaluate_online(predictor, test, (5, 20), cfg.lsf_degree)
        out["memories_after"] = len(model.net.memory)
    return out


def bench_kitti(args: argparse.Namespace) -> None:
    cfg = load_config(args.config).prediction.model_copy(
        update={"past_steps": KITTI_PAST, "future_steps": KITTI_FUTURE, "hz": KITTI_HZ}
    )
    folds = kitti_folds(sorted(args.data.glob("*.txt")), args.folds)
    jobs = [(args, cfg, folds, i) for i in range(len(folds))]
    if args.jobs > 1:  # one process per fold, one thread each
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            done = pool.starmap(kitti_fold, jobs)
    else:
        done = [kitti_fold(*job) for job in jobs]
    for fold in done:
        print(f"\n### {fold['head']}\n\n{fold['report'].table()}")
        if args.online:
            print(f"\nwith the memory written online ({fold['memories_after']} memories at the end):\n")
            print(fold["online"].table(), flush=True)
    reports = [fold["report"] for fold in done]
    minutes = [fold["minutes"] for fold in done]
    scores = pooled(reports)
    results = {"folds": [[f.name for f in fold] for fold in folds], "minutes": minutes, "pooled": scores}
    title = f"KITTI trajectories, {args.folds}-fold cross-validation over drives, ADE/FDE (m)"
    title += f", {np.mean(minutes):.1f} min {'CPU' if args.cpu else 'wall'} time of training per fold"
    print(f"\n### {title}\n\n{pooled_table(scores, KITTI_ANCHORS)}")
    if args.online:
        results["pooled_online"] = pooled([fold["online"] for fold in done])
        print(f"\n### the same, memory written online\n\n{pooled_table(results['pooled_online'], {})}")
    end = reports[0].horizons[-1][0]
    cv = scores["constant velocity"][end][1]
    for label, table in (("", scores), (" online", results.get("pooled_online", {}))):
        for name, row in table.items():
            if name.startswith("rugslam"):
                print(f"{name}{label}: FDE at {end} = {row[end][1] / cv:.3f} x constant velocity")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "kitti.json").write_text(json.dumps(results, indent=2) + "\n")


def summary(results: dict[str, dict[str, tuple[float, float]]], title: str, anchors: dict) -> str:
    """Markdown: ADE/FDE at the horizon's end per scene and on average, ours then published anchors."""
    scenes = list(results)
    methods = list(next(iter(results.values())))
    head = "| method | " + " | ".join(scenes) + " | average |"
    lines = [f"\n### {title}\n", head, "|---|" + "---|" * (len(scenes) + 1)]
    for m in methods:
        vals = [results[s][m] for s in scenes]
        avg = np.mean(vals, axis=0)
        lines.append(
            f"| {m} | " + " | ".join(f"{a:.3f}/{f:.3f}" for a, f in vals) + f" | {avg[0]:.3f}/{avg[1]:.3f} |"
        )
    for name, table in anchors.items():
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
        cfg = PredictionConfig()
        spec = MantraSpec(2, past, future, decoder_stride=-(-future // cfg.decoder_max_steps))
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


def bench_runs(args: argparse.Namespace) -> None:
    from rugslam.objects.prediction.run_windows import RunInputs, record_run, replay_futures, score_replay

    args.cache.mkdir(parents=True, exist_ok=True)
    cfg = load_config(args.config).prediction if args.config else PredictionConfig()
    # (label, config, online writing)
    methods = [
        (f"Kalman filter (accel {a:g})", cfg.model_copy(update={"model_dir": None, "kf_accel_std_mps2": a}),
         False)  # fmt: skip
        for a in [cfg.kf_accel_std_mps2, *args.kf_accel]
    ]
    for m in args.model:
        methods.append((m, cfg.model_copy(update={"model_dir": m}), False))
        if args.online:
            methods.append((f"{m}, memory written online", cfg.model_copy(update={"model_dir": m}), True))
    print("| scenario | " + " | ".join(label for label, _, _ in methods) + " | scored |")
    print("|---|" + "---|" * (len(methods) + 1))
    for sim in args.sims:
        path = args.cache / f"{sim.name}.npz"
        if not path.is_file():
            start = time.process_time()
            record_run(sim / "bag").save(path)
            _log(f"{sim}: recorded in {(time.process_time() - start) / 60:.1f} CPU min")
        run = RunInputs.load(path)
        cells, scored = [], set()
        for _, method_cfg, online in methods:
            predictor = Predictor.from_config(method_cfg)  # a fresh memory for each replay
            s = score_replay(run, sim, replay_futures(run, predictor, online))
            last = s.horizons[-1][0]
            cells.append(f"{s.ade[last]:.3f} / {s.fde[last]:.3f}")
            scored.add(s.scored)
        print(f"| {sim.name} | " + " | ".join(cells) + f" | {'/'.join(map(str, sorted(scored)))} |")


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="what", required=True)
    eth = sub.add_parser("eth", help="ETH/UCY leave-one-out table")
    eth.add_argument("--minutes", type=float, default=3.0, help="training budget per split, min")
    eth.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    eth.add_argument("--seed", type=int, default=0)
    eth.add_argument("--out", type=Path, default=Path("out/bench_prediction"), help="models and JSON go here")
    eth.add_argument("--reuse", action="store_true", help="score the models already in --out, no training")
    eth.set_defaults(func=bench_eth)
    kitti = sub.add_parser("kitti", help="cross-validation over the KITTI drives (2D, 10 Hz, 20/40)")
    kitti.add_argument("--minutes", type=float, default=8.0, help="training budget per fold, min")
    kitti.add_argument("--folds", type=int, default=4, help="folds of drives")
    kitti.add_argument("--cpu", action="store_true", help="the budget is CPU time of each fold's process")
    kitti.add_argument("--jobs", type=int, default=1, help="folds trained at once, one process each")
    kitti.add_argument("--online", action="store_true", help="also score with the memory written online")
    kitti.add_argument("--config", help="YAML overlay (its prediction section)")
    kitti.add_argument("--reuse", action="store_true", help="score the models already in --out, no training")
    kitti.add_argument("--seed", type=int, default=0)
    kitti.add_argument("--data", type=Path, default=KITTI, help="folder of drive_NNNN.txt files")
    kitti.add_argument(
        "--out", type=Path, default=Path("out/bench_prediction"), help="models and JSON go here"
    )
    kitti.set_defaults(func=bench_kitti)
    sim = sub.add_parser("sim", help="train on sim03..sim07, test on sim00..sim02 (3D, 10 Hz)")
    sim.add_argument("--minutes", type=float, default=5.0, help="training budget, min")
    sim.add_argument("--past", type=int, default=20, help="observed frames (10 Hz)")
    sim.add_argument("--future", type=int, default=40, help="predicted frames (10 Hz)")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--model", help="score this model folder ('shipped': the package's) instead of training")
    sim.add_argument("--data", type=Path, default=Path("out/sim_trajectories"), help="trajectory files")
    sim.add_argument("--out", type=Path, default=Path("out/bench_prediction"), help="model and JSON go here")
    sim.set_defaults(func=bench_sim)
    speed = sub.add_parser("speed", help="inference time of one batched call")
    speed.add_argument("--tracks", type=int, default=20)
    speed.add_argument("--memory", type=int, default=5000, help="memories in the model")
    speed.add_argument("--repeats", type=int, default=200)
    speed.set_defaults(func=bench_speed)
    runs = sub.add_parser("runs", help="predictors inside rugslam map's runs of simulator folders")
    runs.add_argument("sims", type=Path, nargs="+", help="rugslam sim folders (bag/ and ground_truth/)")
    runs.add_argument("--model", nargs="*", default=[], help="model folders ('shipped': the package's)")
    runs.add_argument("--config", help="YAML overlay (its prediction section: K, selection rule)")
    runs.add_argument("--kf-accel", type=float, nargs="*", default=[], help="more KF columns, m/s^2")
    runs.add_argument("--online", action="store_true", help="each model also with its memory written online")
    runs.add_argument("--cache", type=Path, default=Path("out/prediction_runs"), help="recorded inputs")
    runs.set_defaults(func=bench_runs)
    args = parser.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
