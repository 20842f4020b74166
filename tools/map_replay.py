"""The static mapper alone, replayed on the inputs a whole `rugslam map` run gave it; why dynamic points stay.

    python tools/map_replay.py capture SIM_DIR CAPTURE [--frames 200]
    python tools/map_replay.py replay CAPTURE OUT [--config CFG.yaml]
    python tools/map_replay.py causes SIM_DIR CAPTURE [--config CFG.yaml] [--markdown]

``capture`` runs `rugslam map` with its defaults (estimated poses, the sensor detector, tracking,
prediction) on SIM_DIR/bag into CAPTURE/run and keeps, per sweep, what the pipeline hands the
:class:`~rugslam.mapping.removal.StaticMapper`: the deskewed points in ``map`` (float32), their
times, the valid mask, the sensor pose, the confirmed tracks, the predicted futures and the
lidar detections (CAPTURE/sweeps/NNNNNN.pkl, about 2 MB a sweep). The upstream stages cost some
five times the mapper, so choosing the mapper's parameters on training scenarios replays only it.

``replay`` runs the mapper (MappingConfig from ``--config``, a `rugslam config`-style YAML with
a ``mapping:`` section; defaults otherwise) over a capture and writes OUT/labels, static_map.pcd,
raw_map.pcd and poses_tum.txt (the run's), so that ``rugslam eval map SIM_DIR OUT`` scores it; it
prints the mapper's CPU ms per sweep.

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
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import pickle
import shutil
import time
from collections import Counter
from pathlib import Path

import numpy as np

from rugslam.config import Config, MappingConfig, load_config
from rugslam.geometry import transform_points, voxel_keys
from rugslam.io.labels import STATIC, label_path, write_labels
from rugslam.mapping.export import write_pcd
from rugslam.mapping.removal import StaticMapper
from rugslam.types import NS_PER_S, Futures

#: m, a track is near an actor when a report's centre lies this close to the actor's points' centroid (x-y)
NEAR_M = 1.0


# -- capture ---------------------------------------------------------------------------------


def capture(sim: Path, cap: Path, frames: int | None) -> None:
    from rugslam.pipeline import run_map

    sweeps_dir = cap / "sweeps"
    sweeps_dir.mkdir(parents=True, exist_ok=True)

    def keep(result) -> None:  # the arguments Pipeline._clean builds, from the same result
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
            "tracks": list(result.tracks.records()) if result.tracks is not None else [],
            "futures": futures, "detections": dets,
        }  # fmt: skip
        with open(sweeps_dir / f"{result.index:06d}.pkl", "wb") as fh:
            pickle.dump(rec, fh, protocol=pickle.HIGHEST_PROTOCOL)

    run_map(sim / "bag", cap / "run", max_frames=frames, on_step=keep, report=False)


def _sweeps(cap: Path):
    for path in sorted((cap / "sweeps").glob("*.pkl")):
        with open(path, "rb") as fh:
            yield pickle.load(fh)


def _mapper_args(rec: dict) -> tuple:
    valid = rec["valid"]
    times = rec["stamp_ns"] + np.round(rec["rel_s"].astype(np.float64) * NS_PER_S).astype(np.int64)
    fut = None
    if rec["futures"] is not None:
        ids, step, sel = rec["futures"]
        fut = Futures(ids, step, sel, np.zeros((len(ids), 0) + sel.shape[1:]), np.zeros(len(ids), bool))
    return (rec["index"], rec["points"].astype(np.float64), times, valid, rec["tracks"], rec["T"],
            rec["intensity"], fut, None)  # fmt: skip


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


def replay(cap: Path, out: Path | None, mcfg: MappingConfig, voxel_m: float, explain: bool = False):
    """Run the mapper over a capture: (mapper, {sweep: labels}, {sweep: per-point why code},
    the mapper's CPU ms per sweep)."""
    mapper = (_Explaining if explain else StaticMapper)(mcfg, voxel_m)
    labels: dict[int, np.ndarray] = {}
    why: dict[int, np.ndarray] = {}
    groups: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    cpu = 0.0

    def take(done: list) -> None:
        for i, lab in done:
            labels[i] = lab
            if explain and i in groups:  # per valid point, its voxel's code
                valid_idx, inverse = groups.pop(i)
                code = np.full(len(lab), -1, np.int8)
                w = mapper.why.pop(i, None)
                if w is not None:
                    code[valid_idx] = w[inverse]
                why[i] = code
            if out is not None:
                write_labels(label_path(out / "labels", i), lab)

    if out is not None:
        shutil.rmtree(out / "labels", ignore_errors=True)
        (out / "labels").mkdir(parents=True)
    for rec in _sweeps(cap):
        args = _mapper_args(rec)
        t0 = time.process_time()
        done = mapper.add_sweep(*args)
        cpu += time.process_time() - t0
        if explain:
            p = mapper._pending[-1]
            groups[p.index] = (p.valid_idx, p.groups.inverse)
        take(done)
    t0 = time.process_time()
    done = mapper.finish()
    cpu += time.process_time() - t0
    take(done)
    if out is not None:
        write_pcd(out / "static_map.pcd", mapper.static_points())
        write_pcd(out / "raw_map.pcd", mapper.raw_points())
        shutil.copy(cap / "run" / "poses_tum.txt", out / "poses_tum.txt")
    return mapper, labels, why, 1000 * cpu / max(len(labels), 1)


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

    _, labels, why, _ = replay(cap, None, mcfg, voxel_m, explain=True)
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
        _, labels, _, ms = replay(cap, None, cfg, voxel_m)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("sim", type=Path)
    c.add_argument("capture", type=Path)
    c.add_argument("--frames", type=int, default=200)
    r = sub.add_parser("replay")
    r.add_argument("capture", type=Path)
    r.add_argument("out", type=Path)
    r.add_argument("--config", type=Path)
    k = sub.add_parser("causes")
    k.add_argument("sim", type=Path)
    k.add_argument("capture", type=Path)
    k.add_argument("--config", type=Path)
    g = sub.add_parser("grid")
    g.add_argument("sim", type=Path)
    g.add_argument("capture", type=Path)
    g.add_argument("variants", nargs="*", default=[""], help="key=value,... overrides of the mapping section")
    g.add_argument("--config", type=Path)
    a = ap.parse_args()
    if a.cmd == "capture":
        capture(a.sim, a.capture, a.frames)
    elif a.cmd == "replay":
        mcfg, voxel_m = _mapping_config(a.config)
        mapper, labels, _, ms = replay(a.capture, a.out, mcfg, voxel_m)
        print(f"{len(labels)} sweeps, mapper {ms:.1f} CPU ms per sweep")
    elif a.cmd == "grid":
        mcfg, voxel_m = _mapping_config(a.config)
        grid(a.sim, a.capture, a.variants or [""], mcfg, voxel_m)
    else:
        mcfg, voxel_m = _mapping_config(a.config)
        _print_causes(*causes(a.sim, a.capture, mcfg, voxel_m))


if __name__ == "__main__":
    main()
