"""Profile: what grows over a run, per stage: the CPU of each stage in consecutive windows of sweeps.

    python tools/profile_growth.py RECORDING_OR_BAG [--max-frames N] [--window W] [--objects]
                                   [--config FILE]

The same probes as ``tools/profile_pipeline.py`` (each wraps a function with a timer of the
calling thread's CPU time, ``time.thread_time``, so other jobs on a shared machine do not
inflate them; times are inclusive), read out every ``W`` sweeps instead of once at the end:
one row per window with the main thread's CPU ms per sweep (the bag is decoded on it too,
a cost per sweep that does not grow), the keyframes and loop closures
so far, the local map's points, and the CPU ms per sweep of every probe that costs at least
0.5 ms in some window. A stage whose cost rises from row to row grows with the run (with the
history of the run, or with the area mapped so far); one that stays level does not. Odometry
alone (``Odometry.process``) unless ``--objects`` (``Pipeline.step``, every stage on the main
thread, the mapper inline).

``--memory`` also traces Python's allocations (tracemalloc: numpy arrays included, slower) and
prints a second table: per window, the MiB still held that were allocated in each source file
(the files holding most at the end), which says what the memory grows with.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

from profile_pipeline import PROBES, Probes, bag_path, one_process

from rugslam.config import Config, load_config
from rugslam.errors import RugslamError
from rugslam.io.bag_reader import open_bag
from rugslam.pipeline import Pipeline
from rugslam.threads import single_threaded_blas

#: A probe is listed when some window spends at least this many CPU ms per sweep in it.
MIN_MS = 0.5
#: Source files listed in the memory table (those holding most at the end).
MEMORY_FILES = 10
#: Frames kept per traced allocation: enough to reach the rugslam caller of a numpy call.
TRACE_FRAMES = 8


def held_by_file() -> dict[str, float]:
    """MiB of live traced allocations per rugslam source file: each allocation is charged to
    the innermost rugslam frame of its traceback (a numpy call inside the mapper is the
    mapper's), else to the file that made it."""
    out: dict[str, float] = {}
    for stat in tracemalloc.take_snapshot().statistics("traceback"):
        frames = [f.filename for f in reversed(stat.traceback)]  # innermost first (tracemalloc: last)
        name = next((f for f in frames if "/rugslam/" in f), frames[0])
        for marker in ("/rugslam/", "/site-packages/", "/lib/python"):
            if marker in name:
                name = name[name.rindex(marker) + 1 :]
                break
        out[name] = out.get(name, 0.0) + stat.size / 2**20
    return out


def windows(
    path: Path, cfg: Config, objects: bool, max_frames: int | None, window: int, memory: bool = False
) -> list[dict]:
    """One dict per window of ``window`` sweeps: ``sweeps`` (first, last), ``main_ms``,
    ``keyframes``, ``loops``, ``local_map``, ``probes`` {label: CPU ms per sweep} and, with
    ``memory``, ``held`` {source file: MiB held at the window's end}."""
    probes = Probes()
    probes.install(PROBES)
    rows: list[dict] = []
    if memory:
        tracemalloc.start(TRACE_FRAMES)
    try:
        with open_bag(bag_path(path)) as bag:
            pipeline = Pipeline.from_bag(bag, one_process(cfg), objects=objects)
            if objects and pipeline.mapping is not None:  # the mapper inline: on the main thread's clock
                pipeline.mapping.close()
                pipeline.mapping = None
            odometry = pipeline.odometry
            seen = dict(probes.cpu_s)
            start, main0 = 0, time.thread_time()
            for n, frame in enumerate(pipeline.frames(bag), start=1):
                if objects:
                    pipeline.step(frame)
                else:
                    odometry.process(frame)
                if n % window == 0 or n == max_frames:
                    now = time.thread_time()
                    count = n - start
                    rows.append({
                        "sweeps": (start, n),
                        "main_ms": 1e3 * (now - main0) / count,
                        "keyframes": len(odometry.keyframe_list),
                        "loops": len(odometry.loop_closures),
                        "local_map": odometry.local_map_size,
                        "probes": {k: 1e3 * (v - seen.get(k, 0.0)) / count for k, v in probes.cpu_s.items()},
                        "held": held_by_file() if memory else {},
                    })  # fmt: skip
                    seen, start, main0 = dict(probes.cpu_s), n, time.thread_time()
                if max_frames is not None and n >= max_frames:
                    break
    finally:
        probes.remove()
        if memory:
            tracemalloc.stop()
    return rows


def format_rows(rows: list[dict]) -> str:
    """A markdown table: a row per window, a column per probe that matters."""
    labels = [label for label, _ in PROBES if any(r["probes"].get(label, 0.0) >= MIN_MS for r in rows)]
    head = [
        "sweeps",
        "main CPU ms/sweep",
        "keyframes",
        "loops",
        "local map (points; vgicp: voxels)",
        *(lb.strip() for lb in labels),
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        first, last = r["sweeps"]
        counts = [str(r["keyframes"]), str(r["loops"]), str(r["local_map"])]
        stages = [f"{r['probes'].get(lb, 0.0):.1f}" for lb in labels]
        cells = [f"{first}-{last}", f"{r['main_ms']:.1f}", *counts, *stages]
        lines.append("| " + " | ".join(cells) + " |")
    if rows[-1]["held"]:
        last = rows[-1]["held"]
        files = sorted(last, key=last.get, reverse=True)[:MEMORY_FILES]
        lines += ["", "MiB held (tracemalloc), by the file that allocated it:", ""]
        lines += ["| sweeps | all | " + " | ".join(files) + " |", "|" + "---|" * (len(files) + 2)]
        for r in rows:
            held = [f"{r['held'].get(f, 0.0):.1f}" for f in files]
            lines.append(f"| {r['sweeps'][1]} | {sum(r['held'].values()):.1f} | " + " | ".join(held) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="a simulator recording (with bag/) or a bag")
    parser.add_argument("--max-frames", type=int, default=None, help="sweeps at most (default: all)")
    parser.add_argument("--window", type=int, default=500, help="sweeps per row (default 500)")
    parser.add_argument("--objects", action="store_true", help="the whole pipeline, not the odometry alone")
    parser.add_argument("--config", type=Path, default=None, help="a config YAML (default: the defaults)")
    parser.add_argument("--memory", action="store_true", help="also the memory held, by source file (slower)")
    args = parser.parse_args(argv)
    if not args.recording.exists():
        print(f"error: {args.recording} does not exist", file=sys.stderr)
        return 2
    if args.window < 1:
        print("error: --window must be at least 1", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args.config)
        with single_threaded_blas():
            rows = windows(args.recording, cfg, args.objects, args.max_frames, args.window, args.memory)
    except RugslamError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not rows:
        print(f"error: no sweeps in {args.recording}", file=sys.stderr)
        return 2
    what = "whole pipeline, the mapper inline" if args.objects else "odometry alone"
    print(f"{args.recording}: {rows[-1]['sweeps'][1]} sweeps, {what}")
    print(format_rows(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
