"""The static mapper alone, replayed on the inputs a whole `rugslam map` run gave it: its CPU time, its
outputs' digest, variants' scores, and why dynamic points stay.

    python tools/map_replay.py capture SIM_DIR_OR_BAG CAPTURE [--frames 200] [--config CFG.yaml]
    python tools/map_replay.py replay CAPTURE [OUT] [--config CFG.yaml] [--repeat R] [--digest]
                                      [--whole-sweeps] [--cprofile K]
    python tools/map_replay.py causes SIM_DIR CAPTURE [--config CFG.yaml]
    python tools/map_replay.py grid SIM_DIR CAPTURE ["key=value,..." ...] [--config CFG.yaml]

``capture`` runs `rugslam map` (its defaults, or ``--config``: estimated poses, the sensor
detector, tracking, prediction) on SIM_DIR/bag (or a bag) into CAPTURE/run and keeps, per sweep,
what the pipeline hands the :class:`~rugslam.mapping.removal.StaticMapper`: the deskewed points
in ``map`` (float32), their times, the valid mask, the sensor pose, the confirmed tracks, the
predicted futures, the mapper's detection boxes and the lidar detections
(CAPTURE/sweeps/NNNNNN.pkl, about 2 MB a sweep, written as the run goes). The upstream stages
cost some five times the mapper, so timing the mapper or choosing its parameters replays only it.

``replay`` gives those sweeps, one file at a time, to a fresh mapper (MappingConfig from
``--config``, a `rugslam config`-style YAML with a ``mapping:`` section; defaults otherwise),
then ``finish``, and prints the mapper's CPU ms per sweep (``time.thread_time`` around its calls:
other jobs on a shared machine do not inflate it, reading the capture is not counted): the
median over the calls that committed one sweep (one sweep taken and one decided: the steady
state) and the mean (every call's time, ``finish`` included, over the sweeps), and the mapper's
own per-stage means (:meth:`StaticMapper.timing_ms`). ``--repeat R`` replays R times and reports
the fastest replay (the least disturbed by other jobs); ``--digest`` prints a sha256 of the
labels and of both maps, so that a faster mapper can be shown to give the very same outputs;
``--cprofile K`` prints cProfile's K functions with the most own time (its overhead inflates the
times). The work behind the times is printed too: valid points, residual candidates.
With OUT it writes OUT/labels, static_map.pcd, raw_map.pcd and poses_tum.txt (the run's), so
that ``rugslam eval map SIM_DIR OUT`` scores it. ``--whole-sweeps`` hands each sweep over as N
rows (NaN where not valid), as the pipeline did before 9c1c574: for replays on older code
(``PYTHONPATH`` at an older checkout's ``rugslam/``), whose mapper takes no valid-only sweeps.

``causes`` replays likewise and sorts every dynamic truth point that the mapper kept (and the
ERASOR voxels they preserve) by why it stayed:
- ``never tracked``: no track of the run came near its actor (within ``NEAR_M`` of the actor's
  points' centroid, at a report's instant) at any sweep; split by the actor's range;
- ``before birth`` / ``after death`` / ``gap``: its actor was tracked, but not around this
  sweep (before the first report near it, after the last, or in between);
- ``tracked, outside box``: a track was near the actor at this sweep but the point fell
  outside its (grown) box: ``feet`` where the point is within 0.3 m of the actor's lowest point,
  ``body`` otherwise;
with, for the points no box took, why the residual test kept them (``explained``: the map
already held the voxel from enough sweeps; ``low residual``; ``not seen free``: too few
other sweeps' rays passed behind it; ``veto``), and whether the actor was standing still
(truth speed below 0.2 m/s).

``grid`` scores variants of the mapping section (``key=value`` overrides) on one capture with
`rugslam eval map`'s scores, the truth read once.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import cProfile
import hashlib
import pickle
import pstats
import shutil
import sys
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rugslam.config import Config, MappingConfig, load_config
from rugslam.geometry import transform_points, voxel_keys
from rugslam.io.labels import STATIC, label_path, write_labels
from rugslam.mapping.export import write_pcd
from rugslam.mapping.removal import StaticMapper
from rugslam.threads import single_threaded_blas
from rugslam.types import NS_PER_S, Futures

#: m, a track is near an actor when a report's centre lies this close to the actor's points' centroid (x-y)
NEAR_M = 1.0


# -- capture ---------------------------------------------------------------------------------


def bag_path(path: Path) -> Path:
    """A simulator recording's bag (``RECORDING/bag``) or the path itself."""
    return path / "bag" if (path / "bag").exists() else path


def capture(source: Path, cap: Path, frames: int | None, cfg: Config | None = None) -> int:
    """Run `rugslam map` on ``source`` (a recording or a bag) into ``cap``/run, keeping each
    sweep's mapper inputs in ``cap``/sweeps as it goes; how many sweeps were kept."""
    from rugslam.pipeline import mapper_tracks, run_map

    mapping = (cfg or Config()).mapping
    sweeps_dir = cap / "sweeps"
    shutil.rmtree(sweeps_dir, ignore_errors=True)  # a capture is one run's sweeps, never a mix
    sweeps_dir.mkdir(parents=True)
    kept = 0

    def keep(result) -> None:  # noqa: ANN001 - the arguments Pipeline._clean builds, from the same result
        nonlocal kept
        sweep, valid = result.sweep, result.valid
        points = np.full((len(sweep), 3), np.nan, np.float32)
        points[valid] = transform_points(result.T_map_lidar, result.points())
        rel = np.zeros(len(sweep), np.float32)
        rel[valid] = result.estimate.times_s
        f = result.futures
        futures = None if f is None else (np.asarray(f.track_ids), int(f.step_ns), np.asarray(f.selected))
        d = result.detections
        dets = None if d is None else (d.boxes, d.scores, d.classes)
        rec = {
            "index": result.index, "stamp_ns": int(sweep.stamp_ns), "points": points, "rel_s": rel,
            "valid": np.asarray(valid, bool), "T": np.asarray(result.T_map_lidar),
            "intensity": sweep.intensity,
            "tracks": mapper_tracks(result, mapping.clean_unreported_tracks),
            "futures": futures, "detections": dets, "map_boxes": result.map_boxes,
        }  # fmt: skip
        with open(sweeps_dir / f"{result.index:06d}.pkl", "wb") as fh:
            pickle.dump(rec, fh, protocol=pickle.HIGHEST_PROTOCOL)
        kept += 1

    run_map(bag_path(source), cap / "run", cfg, max_frames=frames, on_step=keep, report=False)
    return kept


def _sweeps(cap: Path) -> Iterator[dict]:
    """The capture's sweeps in order, read one file at a time (a capture may not fit in memory)."""
    for path in sorted((cap / "sweeps").glob("*.pkl")):
        with open(path, "rb") as fh:
            yield pickle.load(fh)


def _mapper_args(rec: dict, whole: bool = False) -> tuple:
    """StaticMapper.add_sweep's arguments from one captured sweep, as Pipeline._clean builds them:
    the valid points alone with their mask, or with ``whole`` N rows (NaN where not valid), as the
    pipeline handed them over before 9c1c574 (for replays on an older mapper's code)."""
    valid = rec["valid"]
    rel, points = rec["rel_s"], rec["points"]
    if not whole:
        rel, points = rel[valid], points[valid]
    times = rec["stamp_ns"] + np.round(rel.astype(np.float64) * NS_PER_S).astype(np.int64)
    fut = None
    if rec["futures"] is not None:
        ids, step, sel = rec["futures"]
        fut = Futures(ids, step, sel, np.zeros((len(ids), 0) + sel.shape[1:]), np.zeros(len(ids), bool))
    return (rec["index"], points.astype(np.float64), times, valid, rec["tracks"], rec["T"],
            rec["intensity"], fut, rec.get("map_boxes"))  # fmt: skip


def _mapping_config(path: Path | None) -> tuple[MappingConfig, float]:
    cfg = load_config(path) if path is not None else Config()
    return cfg.mapping, cfg.slam.map_export_voxel_m


# -- replay ------------------------------------------------------------------------------------


class _Explaining(StaticMapper):
    """A StaticMapper that also keeps, per committed sweep, why the residual test kept each voxel."""

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self.why: dict[int, np.ndarray] = {}  # sweep -> (V,) int8 code per voxel (see WHY)

    def _by_residual(self, p, hits):  # noqa: ANN001 - the parent's signature
        out, n = super()._by_residual(p, hits)
        c = self.cfg
        code = np.zeros(len(p.groups), np.int8)  # 0 explained
        cand = np.flatnonzero(hits < c.established_sweeps)
        if len(cand):
            s = self.surface.scores(p.centroids[cand], c.residual_sigma_m, c.surface_min_samples)
            code[cand[s <= c.residual_threshold]] = 1
            cand = cand[s > c.residual_threshold]
        if len(cand):
            newest = None if c.free_future_sweeps is None else p.index + c.free_future_sweeps
            free, veto = self.free.votes(
                p.centroids[cand], p.index, c.free_margin_m, c.free_margin_per_m, c.occupied_veto_s, newest
            )
            code[cand] = np.where(free < c.min_free_sweeps, 2, np.where(veto, 3, 4))
        self.why[p.index] = code
        return out, n


WHY = ("explained", "low residual", "not seen free", "veto", "removed")


@dataclass
class Replay:
    """One replay of a capture on a fresh mapper."""

    mapper: StaticMapper
    labels: dict[int, np.ndarray] = field(default_factory=dict)  # sweep -> labels per input point
    why: dict[int, np.ndarray] = field(default_factory=dict)  # sweep -> per-point WHY code (explain)
    call_ms: list[float] = field(default_factory=list)  # thread CPU ms of each add_sweep, then finish
    committed: list[int] = field(default_factory=list)  # sweeps each of those calls committed

    @property
    def mean_ms(self) -> float:
        """CPU ms per sweep: every call's time (``finish`` too) over the sweeps."""
        return float(np.sum(self.call_ms)) / max(len(self.labels), 1)

    @property
    def median_ms(self) -> float:
        """CPU ms, the median of the calls that took one sweep and committed one (the steady
        state; the first ``delay_sweeps`` calls only take theirs)."""
        ms, n = np.array(self.call_ms[:-1]), np.array(self.committed[:-1])
        steady = ms[n == 1]
        return float(np.median(steady if len(steady) else ms)) if len(ms) else 0.0


def replay(
    cap: Path,
    out: Path | None,
    mcfg: MappingConfig,
    voxel_m: float,
    explain: bool = False,
    whole: bool = False,
) -> Replay:
    """Run a fresh mapper over a capture (writing OUT's labels and maps when ``out`` is given;
    ``whole``: N-row sweeps, see :func:`_mapper_args`)."""
    mapper = (_Explaining if explain else StaticMapper)(mcfg, voxel_m)
    run = Replay(mapper)
    groups: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def take(done: list) -> None:
        for i, lab in done:
            run.labels[i] = lab
            if explain and i in groups:  # per valid point, its voxel's code
                valid_idx, inverse = groups.pop(i)
                code = np.full(len(lab), -1, np.int8)
                w = mapper.why.pop(i, None)
                if w is not None:
                    code[valid_idx] = w[inverse]
                run.why[i] = code
            if out is not None:
                write_labels(label_path(out / "labels", i), lab)

    def timed(call, *args) -> list:  # noqa: ANN001
        t0 = time.thread_time()
        done = call(*args)
        run.call_ms.append(1e3 * (time.thread_time() - t0))
        run.committed.append(len(done))
        return done

    if out is not None:
        shutil.rmtree(out / "labels", ignore_errors=True)
        (out / "labels").mkdir(parents=True)
    for rec in _sweeps(cap):
        done = timed(mapper.add_sweep, *_mapper_args(rec, whole))
        if explain:
            p = mapper._pending[-1]
            groups[p.index] = (p.valid_idx, p.groups.inverse)
        take(done)
    take(timed(mapper.finish))
    if out is not None:
        write_pcd(out / "static_map.pcd", mapper.static_points())
        write_pcd(out / "raw_map.pcd", mapper.raw_points())
        shutil.copy(cap / "run" / "poses_tum.txt", out / "poses_tum.txt")
    return run


def digest(run: Replay) -> dict[str, str]:
    """sha256 (first 16 hex digits) of the labels (in sweep order) and of each map's points and
    intensities: equal digests, equal outputs."""

    def sha(*arrays: np.ndarray) -> str:
        h = hashlib.sha256()
        for a in arrays:
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:16]

    m = run.mapper
    return {
        "labels": sha(*(run.labels[i] for i in sorted(run.labels))),
        "static_map": sha(m.static_points(), m.static_intensities()),
        "raw_map": sha(m.raw_points(), m.raw_intensities()),
    }


def fastest(
    cap: Path, out: Path | None, mcfg: MappingConfig, voxel_m: float, repeat: int = 1, whole: bool = False
) -> Replay:
    """The fastest (least total CPU) of ``repeat`` replays; OUT is written by the first only."""
    best = None
    for k in range(max(repeat, 1)):
        run = replay(cap, out if k == 0 else None, mcfg, voxel_m, whole=whole)
        if best is None or sum(run.call_ms) < sum(best.call_ms):
            best = run
    return best


def summary(run: Replay, digests: bool = False) -> str:
    """The replay's report: CPU ms per sweep (median, mean), per-stage means, digests."""
    stages = ", ".join(f"{k} {v:.2f}" for k, v in run.mapper.timing_ms().items())
    lines = [
        f"{len(run.labels)} sweeps, mapper CPU ms per sweep: median {run.median_ms:.2f}, "
        f"mean {run.mean_ms:.2f} (thread CPU time of its calls)",
        f"per stage (mean CPU ms per committed sweep): {stages}",
    ]
    c = run.mapper.counts
    if c:  # the work behind the times (SweepCounts of the committed sweeps)
        lines.append(
            f"per sweep (mean): {np.mean([x.points for x in c]):.0f} valid points, "
            f"{np.mean([x.candidates for x in c]):.0f} residual candidates tested for free space, "
            f"{np.mean([x.by_tracks for x in c]):.0f} points removed by tracks, "
            f"{np.mean([x.by_residual for x in c]):.0f} by the residual test"
        )
    if digests:
        lines.append("sha256: " + ", ".join(f"{k} {v}" for k, v in digest(run).items()))
    return "\n".join(lines)


# -- causes ------------------------------------------------------------------------------------


def _truth_speed(sim: Path) -> dict[tuple[int, int], float]:
    """(frame, actor id) -> truth speed (m/s, x-y) from objects.csv's consecutive frames."""
    import csv

    rows: dict[int, list[tuple[int, int, float, float]]] = {}
    with open(sim / "ground_truth" / "objects.csv") as fh:
        for r in csv.DictReader(fh):
            rows.setdefault(int(r["id"]), []).append(
                (int(r["frame"]), int(r["stamp_ns"]), float(r["x"]), float(r["y"]))
            )
    out = {}
    for aid, rs in rows.items():
        rs.sort()
        for (f0, t0, x0, y0), (_, t1, x1, y1) in zip(rs, rs[1:] + rs[-1:], strict=True):
            dt = (t1 - t0) / NS_PER_S
            out[(f0, aid)] = float(np.hypot(x1 - x0, y1 - y0) / dt) if dt > 0 else 0.0
    return out


def causes(sim: Path, cap: Path, mcfg: MappingConfig, voxel_m: float) -> tuple[Counter, Counter, dict]:
    """Per cause: kept dynamic points and the ERASOR voxels (0.2 m, true placement) they preserve."""
    from rugslam.eval.map_quality import iter_truth_sweeps

    run = replay(cap, None, mcfg, voxel_m, explain=True)
    labels, why = run.labels, run.why
    recs = {r["index"]: (r["stamp_ns"], r["points"], r["tracks"], r["T"]) for r in _sweeps_light(cap)}
    speed = _truth_speed(sim)
    # per actor: the sweeps at which a track report came near it
    near: dict[int, list[int]] = {}
    per_sweep: dict[int, dict[int, np.ndarray]] = {}  # sweep -> actor -> its point indices
    truth_by_sweep = {}
    for s in iter_truth_sweeps(sim):
        if s.index not in labels:
            continue
        inst = s.instance
        _, pts, tracks, _ = recs[s.index]
        centres = np.array([t.box.center[:2] for t in tracks]).reshape(-1, 2)
        actors = {}
        for a in np.unique(inst[inst != 0]).tolist():
            idx = np.flatnonzero((inst == a) & np.isfinite(pts[:, 0]))
            if len(idx) == 0:
                continue
            actors[a] = idx
            c = pts[idx, :2].mean(axis=0)
            if len(centres) and np.min(np.hypot(*(centres - c).T)) <= NEAR_M:
                near.setdefault(a, []).append(s.index)
        per_sweep[s.index] = actors
        truth_by_sweep[s.index] = (inst, voxel_keys(s.points_map, voxel_m))
    pts_count: Counter = Counter()
    cause_of_key: dict[int, str] = {}
    for k, actors in per_sweep.items():
        lab = labels[k]
        inst, keys = truth_by_sweep[k]
        _, pts, _, T = recs[k]
        origin = T[:3, 3]
        for a, idx in actors.items():
            kept = idx[lab[idx] == STATIC]
            if len(kept) == 0:
                continue
            seen = near.get(a, [])
            rng = float(np.linalg.norm(pts[idx].mean(axis=0) - origin))
            if not seen:
                band = "<15 m" if rng < 15 else ("15-30 m" if rng < 30 else ">30 m")
                cause = f"never tracked ({band})"
            elif k in seen:
                zmin = float(pts[idx, 2].min())
                feet = pts[kept, 2] < zmin + 0.3
                for sub, m in (("feet", feet), ("body", ~feet)):
                    if m.any():
                        _add(
                            pts_count,
                            cause_of_key,
                            f"tracked, outside box ({sub})",
                            kept[m],
                            keys,
                            why[k],
                            a,
                            k,
                            speed,
                            rng,
                        )
                continue
            elif k < seen[0]:
                cause = f"before birth ({_band(seen[0] - k)})"
            elif k > seen[-1]:
                cause = f"after death ({_band(k - seen[-1])})"
            else:
                cause = "gap"
            _add(pts_count, cause_of_key, cause, kept, keys, why[k], a, k, speed, rng)
    vox = Counter(cause_of_key.values())
    n_dyn = _dynamic_voxels(truth_by_sweep, labels)
    kept = sum(v for (_, w), v in pts_count.items() if w != "range")
    return pts_count, vox, {"dynamic_voxels": n_dyn, "dynamic_points_kept": kept}


def _band(sweeps: int) -> str:
    """A time distance in sweeps (10 Hz) as a band of seconds."""
    return "<= 0.5 s" if sweeps <= 5 else ("0.5-2 s" if sweeps <= 20 else "> 2 s")


def _add(pts_count, cause_of_key, cause, kept, keys, why, actor, sweep, speed, rng) -> None:  # noqa: ANN001
    still = speed.get((sweep, actor), 1.0) < 0.2
    label = cause + (", standing" if still else "")
    pts_count[(label, "range")] += rng * len(kept)  # for the points' mean range
    codes = why[kept]
    for c in np.unique(codes).tolist():
        m = codes == c
        res = WHY[c] if c >= 0 else "unused"
        pts_count[(label, res)] += int(m.sum())
        for key in np.unique(keys[kept[m]]).tolist():  # a voxel's first cause counts
            cause_of_key.setdefault(key, label)


def _dynamic_voxels(truth_by_sweep: dict, labels: dict) -> int:
    keys = [keys[(inst != 0) & (labels[k] != 0)] for k, (inst, keys) in truth_by_sweep.items()]
    return len(np.unique(np.concatenate(keys))) if keys else 0


def _sweeps_light(cap: Path):
    for rec in _sweeps(cap):
        yield {k: rec[k] for k in ("index", "stamp_ns", "points", "tracks", "T")}


def _print_causes(pts: Counter, vox: Counter, info: dict) -> None:
    n = max(info["dynamic_voxels"], 1)
    print(f"dynamic voxels {info['dynamic_voxels']}, preserved {sum(vox.values())} "
          f"(RR {100 * (1 - sum(vox.values()) / n):.2f} %); "
          f"dynamic points kept {info['dynamic_points_kept']}")  # fmt: skip
    print("| cause | preserved voxels | % of dynamic voxels | kept points | mean range (m) | of which: "
          + " / ".join(WHY[:4]) + " |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    labels = sorted({c for c, _ in pts}, key=lambda c: -vox.get(c, 0))
    for c in labels:
        total = sum(v for (cc, w), v in pts.items() if cc == c and w != "range")
        split = " / ".join(str(pts.get((c, w), 0)) for w in WHY[:4])
        rng = pts[(c, "range")] / max(total, 1)
        print(f"| {c} | {vox.get(c, 0)} | {100 * vox.get(c, 0) / n:.2f} | {total} | {rng:.1f} | {split} |")


def _variant(base: MappingConfig, spec: str) -> MappingConfig:
    """``base`` with ``key=value,key=value`` overrides (YAML scalars)."""
    import yaml

    data = base.model_dump()
    for item in filter(None, spec.split(",")):
        key, value = item.split("=", 1)
        data[key.strip()] = yaml.safe_load(value)
    return MappingConfig.model_validate(data)


def grid(sim: Path, cap: Path, specs: list[str], mcfg: MappingConfig, voxel_m: float) -> None:
    """Score several mapping variants on one capture, the truth read once (`rugslam eval map`'s scores)."""
    from rugslam.eval.map_quality import MapQuality, _KeySet, iter_truth_sweeps, score_labels

    truth = {s.index: (s.instance != 0, voxel_keys(s.points_map, voxel_m)) for s in iter_truth_sweeps(sim)}
    for spec in specs:
        cfg = _variant(mcfg, spec)
        run = replay(cap, None, cfg, voxel_m)
        labels, ms = run.labels, run.mean_ms
        q = MapQuality()
        sets = {k: _KeySet() for k in ("static", "static_kept", "dynamic", "dynamic_kept")}
        for i in sorted(labels):
            dyn, keys = truth[i]
            score_labels(dyn, labels[i], keys, sets, q)
        q.static_voxels, q.dynamic_voxels = len(sets["static"].merge()), len(sets["dynamic"].merge())
        q.static_voxels_kept = len(sets["static_kept"].merge())
        q.dynamic_voxels_kept = len(sets["dynamic_kept"].merge())
        name = spec or "defaults"
        print(f"{sim.name} [{name}] SA {100 * q.sa:.2f} DA {100 * q.da:.2f} PR {100 * q.pr:.3f} "
              f"RR {100 * q.rr:.2f} F1 {q.f1:.4f} mapper {ms:.1f} CPU ms/sweep", flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture", help="run rugslam map and keep the mapper's inputs per sweep")
    c.add_argument("sim", type=Path, help="a simulator recording (with bag/) or a bag")
    c.add_argument("capture", type=Path)
    c.add_argument("--frames", type=int, default=200, help="sweeps (default 200)")
    r = sub.add_parser("replay", help="a fresh mapper over a capture: CPU ms per sweep, outputs")
    r.add_argument("capture", type=Path)
    r.add_argument("out", type=Path, nargs="?", default=None, help="write labels and maps here")
    r.add_argument("--repeat", type=int, default=1, help="replays; the fastest is reported (default 1)")
    r.add_argument("--digest", action="store_true", help="also print sha256 of the labels and maps")
    r.add_argument("--cprofile", type=int, default=0, metavar="K",
                   help="also print cProfile's K functions with the most own time")  # fmt: skip
    r.add_argument("--whole-sweeps", action="store_true",
                   help="N-row sweeps (NaN where not valid): for a mapper before 9c1c574")  # fmt: skip
    k = sub.add_parser("causes", help="why the kept dynamic points stayed")
    k.add_argument("sim", type=Path)
    k.add_argument("capture", type=Path)
    g = sub.add_parser("grid", help="score variants of the mapping section")
    g.add_argument("sim", type=Path)
    g.add_argument("capture", type=Path)
    g.add_argument("variants", nargs="*", default=[""], help="key=value,... overrides of the mapping section")
    for q in (c, r, k, g):
        q.add_argument("--config", type=Path, default=None, help="a config YAML (default: the defaults)")
    a = ap.parse_args(argv)
    source = a.sim if a.cmd == "capture" else a.capture
    if not source.exists():
        print(f"error: {source} does not exist", file=sys.stderr)
        return 2
    with single_threaded_blas():
        if a.cmd == "capture":
            n = capture(a.sim, a.capture, a.frames, load_config(a.config) if a.config else None)
            print(f"{n} sweeps' mapper inputs in {a.capture / 'sweeps'}")
            return 0
        mcfg, voxel_m = _mapping_config(a.config)
        if a.cmd == "replay":
            profiler = cProfile.Profile() if a.cprofile else None
            if profiler is not None:
                profiler.enable()
            run = fastest(a.capture, a.out, mcfg, voxel_m, a.repeat, a.whole_sweeps)
            if profiler is not None:
                profiler.disable()
            print(summary(run, a.digest))
            if profiler is not None:
                pstats.Stats(profiler).sort_stats("tottime").print_stats(a.cprofile)
        elif a.cmd == "grid":
            grid(a.sim, a.capture, a.variants or [""], mcfg, voxel_m)
        else:
            _print_causes(*causes(a.sim, a.capture, mcfg, voxel_m))
    return 0


if __name__ == "__main__":
    sys.exit(main())
