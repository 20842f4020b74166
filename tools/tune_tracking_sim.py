"""Choose the simulator classes' tracking settings on a training recording, by replaying its detections.

``capture`` runs ``rugslam map`` on a simulator recording once and keeps what its tracker was
handed each sweep (the sensor detector's boxes, lidar frame) beside the run. ``grid`` then
replays the fusion tracker alone on those detections and the run's own poses, once per setting,
and scores each replay as ``rugslam eval run`` scores tracks.csv: the paper's MOTA at 0.5 m over
every reported row (coasting ones too, as tracks.csv has them) and, as Table I of
``tools/bench_paper.py`` does, over the rows a detection supported. A replay takes seconds; the
map run minutes.

    python tools/tune_tracking_sim.py capture /tmp/data/det_train/sim03 out/tune/sim03 --max-frames 200
    python tools/tune_tracking_sim.py grid /tmp/data/det_train/sim03 out/tune/sim03 \\
        report_min_score=null,0.6,0.7 max_coast=3,5

Each ``key=v1,v2`` names a per-class tracking setting (``tracking.classes.<class>.<key>``); it
is set for ``--classes`` (default person and trolley) alike, and the grid is every combination.
Replays ignore one feedback of the full run: the scene memory's exemption of clusters near the
previous sweep's tracks (``detection.context``) stays as the captured run had it.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import yaml

from rugslam.config import Config, load_config
from rugslam.eval.run import aligned_reports, matched_sweeps, truth_on
from rugslam.eval.tracking_sim import score
from rugslam.eval.trajectory import evaluate
from rugslam.io.poses import read_tum
from rugslam.objects.detection.sim_truth import read_truth
from rugslam.objects.tracking.fusion import FusionTracker
from rugslam.pipeline import run_map
from rugslam.results import Results
from rugslam.types import FrameDetections, TrackReport

sys.path.insert(0, str(Path(__file__).parent))
from bench_paper import _load, _save  # noqa: E402


def capture(sim: Path, work: Path, cfg: Config, max_frames: int | None) -> None:
    """``rugslam map`` of ``sim`` into ``work/run``, its tracker's detections in ``work/detections.npz``."""
    detections: list[FrameDetections] = []
    run_map(sim / "bag", work / "run", cfg, max_frames=max_frames, report=False,
            on_step=lambda r: detections.append(r.detections))  # fmt: skip
    _save(work / "detections.npz", detections)


def replay(detections: list[FrameDetections], poses: list, cfg: Config) -> list[TrackReport]:
    """The fusion tracker of ``rugslam map`` (coasting tracks reported) on captured detections."""
    tracker = FusionTracker(cfg.tracking.model_copy(update={"report_coasting": True}))
    return [tracker.step(d, T) for d, T in zip(detections, poses, strict=True)]


def with_settings(cfg: Config, classes: list[str], setting: dict[str, object]) -> Config:
    """``cfg`` with each per-class tracking ``setting`` set for every one of ``classes``."""
    data = cfg.model_dump()
    for name in classes:
        data["tracking"]["classes"][name].update(setting)
    return Config.model_validate(data)


def parse_grid(items: list[str]) -> list[dict[str, object]]:
    """``key=v1,v2`` items -> every combination, values read as YAML (null, numbers, words)."""
    axes = []
    for item in items:
        key, _, values = item.partition("=")
        if not key or not values:
            raise SystemExit(f"tune_tracking_sim: expected key=v1,v2, got {item!r}")
        axes.append([(key, yaml.safe_load(v)) for v in values.split(",")])
    return [dict(combo) for combo in itertools.product(*axes)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("capture", "grid"):
        p = sub.add_parser(name)
        p.add_argument("sim", type=Path, help="a `rugslam sim` recording (bag/ and ground_truth/)")
        p.add_argument("work", type=Path, help="the capture's folder")
        p.add_argument("--config", type=Path, help="configuration YAML (default: the defaults)")
    sub.choices["capture"].add_argument("--max-frames", type=int, default=None)
    grid = sub.choices["grid"]
    grid.add_argument("settings", nargs="*", help="key=v1,v2 per-class tracking settings")
    grid.add_argument("--classes", nargs="+", default=["person", "trolley"])
    args = ap.parse_args(argv)
    cfg = load_config(args.config) if args.config else Config()
    if args.cmd == "capture":
        capture(args.sim, args.work, cfg, args.max_frames)
        return 0

    run = Results.load(args.work / "run")
    detections = _load(args.work / "detections.npz")
    truth = read_truth(args.sim / "ground_truth")
    truth_poses = read_tum(args.sim / "ground_truth" / "lidar_poses_tum.txt")
    alignment = evaluate(run.trajectory, truth_poses).alignment
    truth_run = truth_on(truth, matched_sweeps(run.trajectory.stamps_ns, truth.stamps_ns, args.work / "run"))
    print("| setting | paper MOTA, all rows (%) | FP / FN / IDSW | paper MOTA, measured rows (%) |")
    print("|---|---|---|---|")
    for setting in parse_grid(args.settings):
        reports = replay(detections, list(run.trajectory.poses), with_settings(cfg, args.classes, setting))
        every = score(truth_run, aligned_reports(reports, alignment)).paper
        measured = score(truth_run, aligned_reports([r.measured() for r in reports], alignment)).paper
        label = ", ".join(f"{k}={v}" for k, v in setting.items()) or "(the configuration)"
        print(f"| {label} | {100 * every.mota:.2f} | {every.fp} / {every.fn} / {every.idsw} "
              f"| {100 * measured.mota:.2f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
