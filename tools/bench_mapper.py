"""The static mapper alone: its CPU ms per sweep, replayed on the inputs of a real run.

    python tools/bench_mapper.py record RECORDING_OR_BAG INPUTS.pkl [--max-frames N]
    python tools/bench_mapper.py replay INPUTS.pkl [--repeat R] [--digest]

``record`` runs the whole pipeline (``Pipeline.step``: odometry, detection, tracking,
prediction, with the mapper inline) over the first N sweeps and keeps every call the pipeline
makes to :meth:`rugslam.mapping.removal.StaticMapper.add_sweep` (its arguments: the sweep in
``map``, times, tracks, futures...). ``replay`` gives those calls to a fresh mapper, then
``finish``, and prints the thread CPU ms of each call (``time.thread_time``: other jobs on a
shared machine do not inflate it) as median and mean per sweep, the mapper's own per-stage
means (:meth:`StaticMapper.timing_ms`), and with ``--digest`` a sha256 of the labels and of
both maps (so a faster mapper can be shown to give the very same outputs). ``--repeat`` replays
R times and reports the fastest replay (the least disturbed by other jobs).
"""

from __future__ import annotations

import argparse
import hashlib
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from rugslam.config import Config, load_config
from rugslam.io.bag_reader import open_bag
from rugslam.mapping.removal import StaticMapper
from rugslam.pipeline import Pipeline
from rugslam.threads import single_threaded_blas


def bag_path(path: Path) -> Path:
    """A simulator recording's bag (``RECORDING/bag``) or the path itself."""
    return path / "bag" if (path / "bag").exists() else path


def record(path: Path, cfg: Config, max_frames: int | None) -> list[tuple]:
    """The add_sweep arguments of the first ``max_frames`` sweeps of a whole-pipeline run."""
    cfg = cfg.model_copy(update={"mapping": cfg.mapping.model_copy(update={"thread": False})})
    calls: list[tuple] = []
    original = StaticMapper.add_sweep

    def keep(self: StaticMapper, *args: object) -> list:
        calls.append(args)
        return original(self, *args)

    StaticMapper.add_sweep = keep  # type: ignore[method-assign]
    try:
        with open_bag(bag_path(path)) as bag:
            pipeline = Pipeline.from_bag(bag, cfg)
            for i, frame in enumerate(pipeline.frames(bag)):
                if max_frames is not None and i >= max_frames:
                    break
                pipeline.step(frame)
    finally:
        StaticMapper.add_sweep = original  # type: ignore[method-assign]
    return calls


def replay(calls: list[tuple], cfg: Config) -> tuple[np.ndarray, StaticMapper, list[tuple[int, np.ndarray]]]:
    """CPU ms (this thread) of each add_sweep call on a fresh mapper, the mapper, and its labels."""
    mapper = StaticMapper(cfg.mapping, voxel_m=cfg.slam.map_export_voxel_m)
    ms, labels = [], []
    for args in calls:
        t0 = time.thread_time()
        labels += mapper.add_sweep(*args)
        ms.append(1e3 * (time.thread_time() - t0))
    labels += mapper.finish()
    return np.array(ms), mapper, labels


def digest(mapper: StaticMapper, labels: list[tuple[int, np.ndarray]]) -> dict[str, str]:
    """sha256 (first 16 hex digits) of the labels (in sweep order) and of each map's arrays."""

    def sha(*arrays: np.ndarray) -> str:
        h = hashlib.sha256()
        for a in arrays:
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:16]

    ordered = [v for _, v in sorted(labels, key=lambda kv: kv[0])]
    return {
        "labels": sha(*ordered),
        "static_map": sha(mapper.static_points(), mapper.static_intensities()),
        "raw_map": sha(mapper.raw_points(), mapper.raw_intensities()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="keep the mapper's inputs of a whole-pipeline run")
    rec.add_argument("recording", type=Path, help="a simulator recording (with bag/) or a bag")
    rec.add_argument("inputs", type=Path, help="the file the calls are written to (pickle)")
    rec.add_argument("--max-frames", type=int, default=120, help="sweeps (default 120)")
    rep = sub.add_parser("replay", help="time a fresh mapper on recorded inputs")
    rep.add_argument("inputs", type=Path, help="a file written by record")
    rep.add_argument("--repeat", type=int, default=1, help="replays; the fastest is reported (default 1)")
    rep.add_argument("--digest", action="store_true", help="also print sha256 of the labels and maps")
    for p in (rec, rep):
        p.add_argument("--config", type=Path, default=None, help="a config YAML (default: the defaults)")
    args = parser.parse_args(argv)
    cfg = load_config(args.config)
    with single_threaded_blas():
        if args.command == "record":
            if not args.recording.exists():
                print(f"error: {args.recording} does not exist", file=sys.stderr)
                return 2
            calls = record(args.recording, cfg, args.max_frames)
            args.inputs.write_bytes(pickle.dumps(calls, protocol=pickle.HIGHEST_PROTOCOL))
            print(f"{len(calls)} sweeps' mapper inputs in {args.inputs}")
            return 0
        if not args.inputs.is_file():
            print(f"error: {args.inputs} does not exist", file=sys.stderr)
            return 2
        calls = pickle.loads(args.inputs.read_bytes())
        best = None
        for _ in range(max(args.repeat, 1)):
            ms, mapper, labels = replay(calls, cfg)
            if best is None or ms.sum() < best[0].sum():
                best = ms, mapper, labels
    ms, mapper, labels = best
    print(f"{args.inputs}: {len(ms)} sweeps, mapper CPU ms per sweep: median {np.median(ms):.2f}, "
          f"mean {ms.mean():.2f} (add_sweep calls; thread CPU time)")  # fmt: skip
    stages = mapper.timing_ms()
    per_stage = ", ".join(f"{k} {v:.2f}" for k, v in stages.items())
    print(f"per stage (mean CPU ms per committed sweep): {per_stage}")
    if args.digest:
        print("sha256: " + ", ".join(f"{k} {v}" for k, v in digest(mapper, labels).items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
