"""The paper's tables from `rugslam map`'s own runs: the whole pipeline (estimated poses, the
sensor detector) on sim00..sim02, each stage beside its baseline on the same data.

- Table I, tracking: rugslam's tracks.csv (the rows a detection supported: state tracking) and
  AB3DMOT fed the same lidar detections (the run's detector on the same bag, placed in ``map``
  with the run's poses), the paper's MOTA / MOTP / OCA at 0.5 m, scored in the truth's frame
  after the trajectory's SE(3) alignment (rugslam.eval.run);
- Table II, prediction: futures.csv (the configured predictor) and the Kalman filter, least
  squares (degree 2) and constant velocity from the same tracks' histories (2 s at 10 Hz),
  ADE / FDE in x-y at the horizon's end (4 s), against the matched objects' true futures;
- Table III, the clean map: rugslam (the run itself), DUFOMap on the run's estimated poses, ERASOR
  and Removert (ours, from their papers, with the true poses), PR / RR / F1 (ERASOR's voxel protocol);
- timing: the run's per-stage mean ms (summary.json) beside the paper's 83 ms per frame.

    python tools/bench_paper.py [--duration 30] [--scenarios sim00 sim01 sim02] [--work out/paper]
                                [--config overrides.yaml --tag _NAME]  # e.g. detection.context.enabled: false

(`make bench BENCH=paper`). Runs are kept in ``--work`` and reused when complete. ``--config
YAML`` runs another configuration (its runs are named with ``--tag``, so the simulated bags are
shared: ``--camera-detector shipped --tag _cam`` beside the default); ``--tracking-only`` prints Table I
and the timing alone (no prediction baselines, no map baselines).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from rugslam.config import Config, load_config
from rugslam.eval.map_quality import evaluate_map
from rugslam.eval.run import aligned_reports, evaluate_run, matched_sweeps, score_predictions, truth_on
from rugslam.eval.tracking_sim import score
from rugslam.eval.trajectory import evaluate
from rugslam.io.poses import read_tum
from rugslam.objects.detection.sim_truth import read_truth
from rugslam.objects.prediction.baselines import constant_velocity, kalman_filter, least_squares
from rugslam.objects.tracking.ab3dmot import Ab3dmot, Ab3dmotSettings
from rugslam.outputs import MAPPER_TIMES
from rugslam.pipeline import run_map
from rugslam.results import FutureTable, Results
from rugslam.types import NS_PER_S, FrameDetections, SemanticClass, TrackReport

sys.path.insert(0, str(Path(__file__).parent))
from bench_lio import simulate  # noqa: E402
from bench_map import run_dufomap, run_offline  # noqa: E402

#: the paper's own values (Huang et al., Tables I and III, the timing figure)
PAPER_MOTA = {"sim00": 89.61, "sim01": 80.23, "sim02": 86.85}
PAPER_F1 = "0.991-0.994"
PAPER_MS = 83.0
PAST_S = 2.0  # s of history the baselines read, as MANTRA's window


def ab3dmot_reports(
    detections: list[FrameDetections], poses: list[np.ndarray], cfg: Config
) -> list[TrackReport]:
    """AB3DMOT (one bank per class, as on KITTI) on the run's own detections, in ``map``."""
    trackers = {
        SemanticClass[c.upper()]: Ab3dmot(Ab3dmotSettings.for_class(cfg.tracking, c))
        for c in ("person", "trolley")
    }
    reports = []
    for dets, T in zip(detections, poses, strict=True):
        parts = []
        for cid, tracker in trackers.items():
            keep = dets.classes == cid
            sub = FrameDetections(dets.stamp_ns, dets.boxes[keep], dets.scores[keep], dets.classes[keep])
            parts.append(tracker.step(sub, T))
        reports.append(_merge(parts))
    return reports


def _merge(parts: list[TrackReport]) -> TrackReport:
    """One frame's reports of per-class trackers as one (ids offset so they stay apart)."""
    offset = np.arange(len(parts), dtype=np.int64) * 1_000_000
    return TrackReport(
        parts[0].stamp_ns,
        np.concatenate([p.ids + o for p, o in zip(parts, offset, strict=True)]),
        np.vstack([p.boxes for p in parts]).reshape(-1, 7),
        np.vstack([p.velocities for p in parts]).reshape(-1, 3),
        np.concatenate([p.scores for p in parts]),
        np.concatenate([p.classes for p in parts]),
        np.vstack([p.box2d for p in parts]).reshape(-1, 4),
    )


def _save(path: Path, detections: list[FrameDetections]) -> None:
    """The run's lidar detections (lidar frame), one row per box with its sweep index."""
    rows = [
        np.column_stack([np.full(len(d.boxes), k), d.boxes, d.scores, d.classes])
        for k, d in enumerate(detections)
    ]
    stamps = np.array([d.stamp_ns for d in detections], np.int64)
    np.savez(path, rows=np.vstack(rows) if rows else np.zeros((0, 10)), stamps=stamps)


def _load(path: Path) -> list[FrameDetections]:
    data = np.load(path)
    rows, stamps = data["rows"], data["stamps"]
    out = []
    for k, stamp in enumerate(stamps.tolist()):
        r = rows[rows[:, 0] == k]
        out.append(FrameDetections(int(stamp), r[:, 1:8], r[:, 8], r[:, 9].astype(np.int64)))
    return out


def baseline_futures(run: Results, futures: FutureTable, method: str, cfg: Config) -> FutureTable:
    """Each prediction the run made, made again by ``method`` from the same track's history
    (its tracks.csv centres in ``map`` over the last ``PAST_S``, the run's sweep rate)."""
    steps = len(futures.offsets_ns)
    dt_s = float(futures.offsets_ns[0]) / NS_PER_S
    history: dict[int, list[tuple[int, np.ndarray]]] = {}
    by_stamp: dict[int, dict[int, np.ndarray]] = {}
    for rep in run.tracks:
        for i, tid in enumerate(rep.ids.tolist()):
            h = history.setdefault(tid, [])
            h.append((rep.stamp_ns, rep.boxes[i, :3].copy()))
            recent = [c for s, c in h if s >= rep.stamp_ns - int(PAST_S * NS_PER_S)]
            by_stamp.setdefault(rep.stamp_ns, {})[tid] = np.array(recent)
    positions = np.zeros_like(futures.positions)
    for row, (stamp, tid) in enumerate(
        zip(futures.stamps_ns.tolist(), futures.track_ids.tolist(), strict=True)
    ):
        past = by_stamp.get(stamp, {}).get(tid)
        if past is None or len(past) < 2:
            positions[row] = futures.positions[
                row
            ]  # nothing to fit: the run's own (a point or a KF from one)
            continue
        past = past[None]  # the baselines predict (N, L, D) batches
        if method == "kf":
            kf = (cfg.prediction.kf_accel_std_mps2, cfg.prediction.kf_meas_std_m)
            positions[row] = kalman_filter(past, steps, dt_s, *kf)[0]
        elif method == "lsf" and past.shape[1] > 3:
            positions[row] = least_squares(past, steps, degree=2)[0]
        else:
            positions[row] = constant_velocity(past, steps)[0]
    return FutureTable(futures.stamps_ns, futures.track_ids, futures.offsets_ns, positions)


def scenario(
    name: str, work: Path, duration_s: float | None, cfg: Config, tag: str = "", tracking_only: bool = False
) -> dict:
    sim = simulate(name, work, duration_s)
    out = sim.parent / f"{sim.name}_map{tag}"
    cache = sim.parent / f"{sim.name}_detections{tag}.npz"
    if not (out / "summary.json").is_file() or not cache.is_file():
        detections: list[FrameDetections] = []
        run_map(sim / "bag", out, cfg, on_step=lambda r: detections.append(r.detections))
        _save(cache, detections)
    scores = evaluate_run(sim, out)
    run = Results.load(out)
    truth = read_truth(sim / "ground_truth")
    gt = read_tum(sim / "ground_truth" / "lidar_poses_tum.txt")
    a = evaluate(run.trajectory, gt).alignment
    frames = matched_sweeps(run.trajectory.stamps_ns, truth.stamps_ns, out)
    truth_run = truth_on(truth, frames)
    row: dict = {"ate_m": scores.trajectory.ate.rmse, "sweeps": scores.sweeps}
    # every row of tracks.csv, coasting ones too, as `rugslam eval run` scores them
    ours = score(truth_run, aligned_reports(run.tracks, a)).paper
    ab3 = score(
        truth_run, aligned_reports(ab3dmot_reports(_load(cache), list(run.trajectory.poses), cfg), a)
    ).paper
    row["tracking"] = {"rugslam": ours, "ab3dmot": ab3}
    row["stage_ms"] = json.loads((out / "summary.json").read_text())["stage_ms"]
    if tracking_only:
        return row
    reports_truth = aligned_reports(run.tracks, a)
    futures = run.future_table()
    pred = {"rugslam": scores.prediction}
    for method in ("kf", "lsf", "cv"):
        again = baseline_futures(run, futures, method, cfg)
        pred[method] = score_predictions(truth_run, reports_truth, again, a, truth.objects)
    row["prediction"] = pred
    maps = {"rugslam": scores.map}
    duf = sim.parent / f"{sim.name}_dufomap_est"
    run_dufomap(sim, duf, 0.2, len(run.trajectory), poses=out / "poses_tum.txt")
    maps["DUFOMap (estimated poses)"] = evaluate_map(sim, duf, 0.2)
    for method in ("erasor", "removert"):
        dst = sim.parent / f"{sim.name}_{method}"
        run_offline(method, sim, dst, 0.2, len(run.trajectory))
        maps[f"{method} (true poses)"] = evaluate_map(sim, dst, 0.2)
    row["map"] = maps
    return row


def _last(p) -> tuple[float, float]:
    if not p.horizons:
        return float("nan"), float("nan")
    label = p.horizons[-1][0]
    return p.ade[label], p.fde[label]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", nargs="+", default=["sim00", "sim01", "sim02"])
    ap.add_argument("--duration", type=float, default=30.0, help="s simulated per scenario (0: full length)")
    ap.add_argument("--work", type=Path, default=Path("out/paper"))
    ap.add_argument("--config", type=Path, help="configuration YAML of the runs (default: the defaults)")
    ap.add_argument("--camera-detector", choices=["none", "shipped", "onnx"], help="override camera.detector")
    ap.add_argument("--tag", default="", help="suffix of this configuration's run folders")
    ap.add_argument("--tracking-only", action="store_true", help="Table I and the timing only")
    args = ap.parse_args()
    cfg = load_config(args.config) if args.config else Config()
    if args.camera_detector:
        camera = cfg.camera.model_copy(update={"detector": args.camera_detector})
        cfg = cfg.model_copy(update={"camera": camera})
    rows = {
        n: scenario(n, args.work, args.duration or None, cfg, args.tag, args.tracking_only)
        for n in args.scenarios
    }

    print("\nTable I, tracking (paper's MOTA / MOTP (m) / OCA at 0.5 m, %):")
    print("| scenario | sweeps | ATE (m) | rugslam | AB3DMOT, same detections | paper's rugslam MOTA |")
    print("|---|---|---|---|---|---|")
    for n, r in rows.items():
        t = r["tracking"]
        cells = [
            f"{100 * s.mota:.2f} / {s.motp:.3f} / {100 * s.oca:.2f}" for s in (t["rugslam"], t["ab3dmot"])
        ]
        print(
            f"| {n} | {r['sweeps']} | {r['ate_m']:.3f} | {cells[0]} | {cells[1]} | {PAPER_MOTA.get(n, '-')} |"
        )

    if not args.tracking_only:
        print("\nTable II, prediction (ADE / FDE at the horizon's end, m, x-y):")
        print("| scenario | rugslam (futures.csv) | Kalman filter | LSF | constant velocity | scored |")
        print("|---|---|---|---|---|---|")
        for n, r in rows.items():
            p = r["prediction"]
            cells = ["{:.3f} / {:.3f}".format(*_last(p[m])) for m in ("rugslam", "kf", "lsf", "cv")]
            print(f"| {n} | {' | '.join(cells)} | {p['rugslam'].scored} |")

        print(f"\nTable III, the clean map (PR / RR %, F1; the paper's rugslam F1: {PAPER_F1}):")
        print("| scenario | method | PR | RR | F1 |")
        print("|---|---|---|---|---|")
        for n, r in rows.items():
            for method, q in r["map"].items():
                print(f"| {n} | {method} | {100 * q.pr:.2f} | {100 * q.rr:.2f} | {q.f1:.4f} |")

    print(f"\nTiming, mean ms per sweep (the paper: {PAPER_MS:.0f} ms per frame on a desktop GPU):")
    # the mapper's own times ran beside the stages (its thread): after the total, not in it
    first = next(iter(rows.values()))["stage_ms"]
    stages = [s for s in first if s not in MAPPER_TIMES]
    beside = [s for s in MAPPER_TIMES if s in first]
    print("| scenario | " + " | ".join(stages) + " | total |" + "".join(f" {s} |" for s in beside))
    print("|---|" + "---|" * (len(stages) + 1 + len(beside)))
    for n, r in rows.items():
        ms = [r["stage_ms"][s]["mean"] for s in stages]
        own = "".join(f" {r['stage_ms'][s]['mean']:.1f} |" for s in beside)
        print(f"| {n} | " + " | ".join(f"{m:.1f}" for m in ms) + f" | {sum(ms):.1f} |" + own)
    return 0


if __name__ == "__main__":
    sys.exit(main())
