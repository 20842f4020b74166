"""Clean static maps on simulated recordings: rugslam's removal and baselines, scored by `eval map`.

    nice -n 10 python tools/bench_map.py [--work out/map] [--duration 30] [--scenarios sim00 sim01 sim02]

Recordings: ``rugslam sim NAME --duration S`` into WORK/NAME (recorded when missing). Every
method sees the same sweeps: the bag's points placed in ``map`` with the ground-truth pose at
each point's own time (what the pipeline's deskew gives with perfect odometry), and writes
WORK/NAME/METHOD/{labels/, static_map.pcd, poses_tum.txt}, scored by
:func:`rugslam.eval.map_quality.evaluate_map` (the `rugslam eval map` command).
Tracks: the simulated detector (TrackingConfig.sim_detector: misses, false positives, noise)
tracked by rugslam's fusion tracker in ``map`` with the true poses, as tools/bench_tracking_sim.py.
Methods:
- rugslam: tracks + residual/free space (MappingConfig defaults);
- rugslam tracks only / residual only: one half each (residual only = no detector at all);
- rugslam, perfect detector: the detector without misses or noise (an upper bound);
- no removal: every point kept (the floor);
- rugslam, sensor detector: rugslam's LidarDetector on each sweep (the bag's points in the
  lidar frame), tracked by the fusion tracker with the true poses, then the mapper;
- rugslam map (whole run): ``rugslam map`` with its defaults on the bag (estimated poses, the
  sensor detector, tracking, prediction, removal), its own labels scored; ms is its mean
  ``clean`` stage (wall, as summary.json reports it);
- DUFOMap (optional extra ``.[baselines]``) at its paper's settings with the true poses, and
  with the poses that whole ``rugslam map`` run estimated (points placed with them);
- Removert and ERASOR, written from their papers (rugslam.mapping.baselines), true poses.
ms per sweep: the mapper's own CPU time per sweep (removal + map update; the CPU time of the
thread that ran it, ``StaticMapper.cpu_ms``, so that jobs sharing the machine do not inflate it
as they do wall time), bag decoding excluded; the
per-stage CPU times are printed under each row. Baselines: their CPU time per sweep likewise.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core per method, as timed (set before numpy loads)

import argparse
import time
from pathlib import Path

import numpy as np

from rugslam.config import Config, MappingConfig
from rugslam.eval.map_quality import MapQuality, evaluate_map, iter_truth_sweeps
from rugslam.geometry import interpolate_pose
from rugslam.io.labels import label_path, moving_labels, write_labels
from rugslam.io.poses import read_tum, write_tum
from rugslam.mapping.export import write_pcd
from rugslam.mapping.removal import StaticMapper
from rugslam.objects.detection import SimDetector, read_truth
from rugslam.objects.detection.sim_detections import perfect
from rugslam.objects.tracking.sim import track_fusion
from rugslam.types import NS_PER_S

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ("sim00", "sim01", "sim02")


def recording(work: Path, name: str, duration_s: float) -> Path:
    out = work / name
    if not (out / "ground_truth" / "objects.csv").is_file():
        from rugslam.sim.record import record
        from rugslam.sim.scenario import load_scenario

        print(f"recording {name} ({duration_s:.0f} s) into {out} ...", flush=True)
        record(load_scenario(name), out, duration_s=duration_s, progress=False)
    return out


def sim_tracks(sim: Path, cfg: Config, exact: bool = False) -> list[list]:
    """Per sweep: the TrackedObject records of the fusion tracker on simulated detections."""
    truth = read_truth(sim / "ground_truth")
    det_cfg = perfect(cfg.tracking.sim_detector) if exact else cfg.tracking.sim_detector
    frames = SimDetector(det_cfg).detect(truth)
    return [r.records() for r in track_fusion(cfg.tracking, truth, frames)]


def fresh_labels(out: Path) -> Path:
    """OUT/labels, emptied: a previous run's labels would be scored too."""
    labels_dir = out / "labels"
    labels_dir.mkdir(parents=True, exist_ok=True)
    for f in labels_dir.glob("*.label"):
        f.unlink()
    return labels_dir


def run_rugslam(
    sim: Path, out: Path, mcfg: MappingConfig, tracks: list[list] | None, voxel_m: float,
    max_sweeps: int | None = None,
) -> float:  # fmt: skip
    """Run the StaticMapper over a recording; write its outputs; ms per sweep."""
    gt = read_tum(sim / "ground_truth" / "lidar_poses_tum.txt")
    mapper = StaticMapper(mcfg, voxel_m)
    labels_dir = fresh_labels(out)
    for s in iter_truth_sweeps(sim):
        k = s.index
        if max_sweeps is not None and k >= max_sweeps:
            break
        rel = s.rel_s if s.rel_s is not None else np.zeros(len(s.points_map), np.float32)
        times = s.stamp_ns + np.round(rel.astype(np.float64) * NS_PER_S).astype(np.int64)
        T_mid = interpolate_pose(gt.poses[k], gt.poses[min(k + 1, len(gt) - 1)], 0.5)
        done = mapper.add_sweep(k, s.points_map, times, None, tracks[k] if tracks else (), T_mid, s.intensity)
        for i, lab in done:
            write_labels(label_path(labels_dir, i), lab)
    for i, lab in mapper.finish():
        write_labels(label_path(labels_dir, i), lab)
    write_pcd(out / "static_map.pcd", mapper.static_points())
    write_pcd(out / "raw_map.pcd", mapper.raw_points())
    write_tum(out / "poses_tum.txt", gt)
    stages = mapper.timing_ms()
    cpu = sum(mapper.cpu_ms) / max(len(mapper.counts), 1)
    wall = ", ".join(f"{k} {v:.1f}" for k, v in stages.items())
    size = f"map {len(mapper.map.index)} voxels, {mapper.map.nbytes / 1e6:.0f} MB"
    print(f"  stages {wall} ms per sweep (CPU); total CPU {cpu:.1f} ms; {size}", flush=True)
    return cpu


def sensor_tracks(sim: Path, cfg: Config, max_sweeps: int | None = None) -> list[list]:
    """Per sweep: the TrackedObject records of the fusion tracker on rugslam's lidar detector
    (the bag's points in the lidar frame, as recorded), in ``map`` with the true sweep-start poses."""
    from rugslam.objects.detection.lidar import LidarDetector
    from rugslam.objects.tracking.fusion import FusionTracker
    from rugslam.types import FrameDetections

    gt = read_tum(sim / "ground_truth" / "lidar_poses_tum.txt")
    detector, tracker = LidarDetector(cfg.detection), FusionTracker(cfg.tracking)
    out = []
    for s in iter_truth_sweeps(sim):
        if max_sweeps is not None and s.index >= max_sweeps:
            break
        found = detector.detect(s.xyz_lidar, s.stamp_ns)
        dets = FrameDetections.from_detections(s.stamp_ns, found, None)
        out.append(tracker.step(dets, gt.poses[s.index]).records())
    return out


def run_pipeline(sim: Path, out: Path, max_sweeps: int | None = None) -> float:
    """`rugslam map` with its defaults on the recording's bag (kept when already there); its
    mean ``clean`` stage ms (wall, from summary.json)."""
    import json

    from rugslam.pipeline import run_map

    if not (out / "summary.json").is_file():
        run_map(sim / "bag", out, max_frames=max_sweeps)
    stage = json.loads((out / "summary.json").read_text())["stage_ms"].get("clean", {})
    return float(stage.get("mean", float("nan")))


def run_dufomap(
    sim: Path, out: Path, voxel_m: float, max_sweeps: int | None = None, poses: Path | None = None
) -> float:
    """DUFOMap at its paper's settings with the true poses (or, given ``poses``, a TUM file of
    estimated ones: each sweep's points placed with them): integrate all, then label each; ms per sweep."""
    from rugslam.eval.map_quality import place_points
    from rugslam.mapping.baselines.dufomap import Dufomap
    from rugslam.mapping.static_map import StaticMap

    gt = read_tum(sim / "ground_truth" / "lidar_poses_tum.txt")
    est = read_tum(poses) if poses is not None else gt
    duf = Dufomap()
    seconds = 0.0

    def sweeps():
        for s in iter_truth_sweeps(sim):
            if max_sweeps is not None and s.index >= max_sweeps:
                break
            k, last = s.index, len(est) - 1
            if k > last:
                break
            if poses is not None:  # re-placed with the estimate (rel_s: each point at its own time)
                T_next = est.poses[k + 1] if k < last else None
                period = (est.stamps_ns[k + 1] - est.stamps_ns[k]) / NS_PER_S if k < last else 0.0
                s.points_map = place_points(s.xyz_lidar, s.rel_s, est.poses[k], T_next, period)
            yield s, interpolate_pose(est.poses[k], est.poses[min(k + 1, last)], 0.5)

    n = 0
    for s, T in sweeps():
        t = time.process_time()
        duf.integrate(s.points_map, T)
        seconds += time.process_time() - t
        n += 1
    t = time.process_time()
    duf.finish()
    seconds += time.process_time() - t
    labels_dir = fresh_labels(out)
    static = StaticMap(voxel_m)
    for s, T in sweeps():
        t = time.process_time()
        dyn = duf.dynamic(s.points_map, T)
        seconds += time.process_time() - t
        write_labels(label_path(labels_dir, s.index), moving_labels(dyn))
        static.add(s.points_map[~dyn])
    write_pcd(out / "static_map.pcd", static.points)
    write_tum(out / "poses_tum.txt", est)
    return seconds * 1000 / max(n, 1)


def run_offline(method: str, sim: Path, out: Path, voxel_m: float, max_sweeps: int | None = None) -> float:
    """Removert or ERASOR (from their papers) on the run's voxel map with the true poses; ms per sweep."""
    from rugslam.geometry import voxel_keys
    from rugslam.mapping.baselines.erasor import erasor
    from rugslam.mapping.baselines.removert import removert
    from rugslam.mapping.static_map import StaticMap, group_by_voxel

    clean = {"removert": removert, "erasor": erasor}[method]

    gt = read_tum(sim / "ground_truth" / "lidar_poses_tum.txt")

    def sweeps():
        for s in iter_truth_sweeps(sim):
            if max_sweeps is not None and s.index >= max_sweeps:
                break
            yield s, interpolate_pose(gt.poses[s.index], gt.poses[min(s.index + 1, len(gt) - 1)], 0.5)

    raw = StaticMap(voxel_m)
    views = []
    t0 = time.process_time()
    for s, T in sweeps():
        g = group_by_voxel(s.points_map, voxel_m)
        raw.add_groups(g.keys, g.sums(s.points_map), g.counts)
        views.append(((g.sums(s.points_map) / g.counts[:, None]).astype(np.float32), T))
    keys, slots = raw.index.items()
    centroids = raw._sums[slots] / raw._counts[slots, None]
    dyn_slot = np.zeros(raw.index.slot_capacity, bool)
    dyn_slot[slots] = clean(centroids, views)
    seconds = time.process_time() - t0
    labels_dir = fresh_labels(out)
    static = StaticMap(voxel_m)
    for s, _ in sweeps():
        dyn = dyn_slot[raw.slots_of(voxel_keys(s.points_map, voxel_m))]
        write_labels(label_path(labels_dir, s.index), moving_labels(dyn))
        static.add(s.points_map[~dyn])
    write_pcd(out / "static_map.pcd", static.points)
    write_tum(out / "poses_tum.txt", gt)
    return seconds * 1000 / max(len(views), 1)


def timing(sim: Path, mcfg: MappingConfig, tracks: list[list], voxel_m: float, sweeps: int = 60) -> str:
    """The mapper alone on sweeps held in memory (no bag decoding, no file writing): CPU and
    wall ms per sweep, median over the sweeps, and the stages' mean CPU ms."""
    gt = read_tum(sim / "ground_truth" / "lidar_poses_tum.txt")
    held = []
    for s in iter_truth_sweeps(sim):
        if s.index >= sweeps:
            break
        k = s.index
        times = s.stamp_ns + np.round(s.rel_s.astype(np.float64) * NS_PER_S).astype(np.int64)
        T = interpolate_pose(gt.poses[k], gt.poses[min(k + 1, len(gt) - 1)], 0.5)
        held.append((k, s.points_map, times, T, s.intensity))
    mapper = StaticMapper(mcfg, voxel_m)
    for k, pts, times, T, inten in held:
        mapper.add_sweep(k, pts, times, None, tracks[k], T, inten)
    mapper.finish()
    cpu, wall = np.median(mapper.cpu_ms[:-1]), np.median(mapper.ms[:-1])
    stages = ", ".join(f"{k} {v:.1f}" for k, v in mapper.timing_ms().items())
    points = np.mean([len(h[1]) for h in held])
    return (
        f"{sim.name}: {len(held)} sweeps of {points:.0f} points: median {cpu:.1f} ms CPU, {wall:.1f} ms wall "
        f"per sweep; mean CPU per stage: {stages}"
    )


def row(label: str, scene: str, q: MapQuality, ms: float | None) -> str:
    g = q.ghosts
    cells = [
        label, scene, f"{100 * q.sa:.2f}", f"{100 * q.da:.2f}", f"{100 * q.aa:.2f}", f"{100 * q.pr:.2f}",
        f"{100 * q.rr:.2f}", f"{q.f1:.4f}", "-" if g is None else f"{100 * g:.3f}",
        "-" if ms is None else f"{ms:.1f}",
    ]  # fmt: skip
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=REPO / "out" / "map", help="recordings and outputs")
    ap.add_argument("--duration", type=float, default=30.0, help="s simulated per scenario when recording")
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--max-sweeps", type=int, default=None, help="only the first N sweeps of each")
    ap.add_argument(
        "--methods", nargs="+", default=["rugslam", "tracks", "residual", "perfect", "none"],
        help="rugslam tracks residual perfect sensor pipeline none dufomap dufomap-est removert erasor",
    )  # fmt: skip
    ap.add_argument("--timing", action="store_true", help="only time the mapper on 60 sweeps held in memory")
    args = ap.parse_args()
    t0 = time.time()
    cfg = Config()
    voxel = cfg.slam.map_export_voxel_m
    base = cfg.mapping
    methods = {
        "rugslam": ("rugslam (sim. detector)", base, "sim"),
        "tracks": ("rugslam tracks only", base.model_copy(update={"residual": False}), "sim"),
        "residual": ("rugslam residual only", base, None),
        "perfect": ("rugslam, perfect detector", base, "perfect"),
        "sensor": ("rugslam, sensor detector (true poses)", base, "sensor"),
        "pipeline": ("rugslam map, whole run (est. poses, sensor detector)", None, None),
        "none": ("no removal", base.model_copy(update={"clean": False}), None),
        "dufomap": ("DUFOMap (true poses, 0.1 m, d_s 0.2, d_p 1)", None, None),
        "dufomap-est": ("DUFOMap (rugslam map's est. poses, 0.1 m, d_s 0.2, d_p 1)", None, None),
        "removert": ("Removert (ours, from its paper; true poses)", None, None),
        "erasor": ("ERASOR (ours, from its paper; true poses)", None, None),
    }
    if args.timing:
        for name in args.scenarios:
            sim = recording(args.work, name, args.duration)
            print(timing(sim, base, sim_tracks(sim, cfg), voxel), flush=True)
        return
    rows: dict[str, list[str]] = {m: [] for m in args.methods}
    totals: dict[str, MapQuality] = {}
    for name in args.scenarios:
        sim = recording(args.work, name, args.duration)
        track_cache: dict[str, list[list]] = {}
        for m in args.methods:
            label, mcfg, source = methods[m]
            tracks = None
            if source is not None:
                if source == "sensor" and source not in track_cache:
                    track_cache[source] = sensor_tracks(sim, cfg, args.max_sweeps)
                if source not in track_cache:
                    track_cache[source] = sim_tracks(sim, cfg, exact=source == "perfect")
                tracks = track_cache[source]
            out = args.work / name / m
            if m == "pipeline":
                ms = run_pipeline(sim, out, args.max_sweeps)
            elif m == "dufomap":
                ms = run_dufomap(sim, out, voxel, args.max_sweeps)
            elif m == "dufomap-est":
                run = args.work / name / "pipeline"
                run_pipeline(sim, run, args.max_sweeps)
                ms = run_dufomap(sim, out, voxel, args.max_sweeps, poses=run / "poses_tum.txt")
            elif m in ("removert", "erasor"):
                ms = run_offline(m, sim, out, voxel, args.max_sweeps)
            else:
                ms = run_rugslam(sim, out, mcfg, tracks, voxel, args.max_sweeps)
            q = evaluate_map(sim, out)
            totals[m] = totals[m] + q if m in totals else q
            rows[m].append(row(label, name, q, ms))
            print(rows[m][-1], flush=True)
    print("\n| method | scenario | SA | DA | AA | PR | RR | F1 | ghosts (%) | ms/sweep |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for m in args.methods:
        print("\n".join(rows[m]))
        print(row(methods[m][0], "all", totals[m], None))
    print(f"\n({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
