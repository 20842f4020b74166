"""Profile: CPU time per stage (and sub-stage) of a run, odometry alone or the whole pipeline.

    python tools/profile_pipeline.py RECORDING_OR_BAG [--max-frames N] [--objects] [--cprofile K]

The bag is read and every frame is given to the odometry alone (``Odometry.process``, as
``tools/bench_lio.py`` times it) or, with ``--objects``, to :meth:`rugslam.pipeline.Pipeline.step`
(detection, tracking, prediction and cleaning too). The functions named in :data:`PROBES` are
wrapped with a timer of the calling thread's CPU time (``time.thread_time``), so other jobs on a
shared machine do not inflate them; times are inclusive (a probe inside another counts in both). Printed: one
row per probe (calls, CPU ms per sweep, ms per call, share of the main thread's CPU time), then
the totals: decoding and the odometry's per-sweep preparation (``Odometry.prepare``: what
``rugslam map`` does in its reading thread, :mod:`rugslam.io.prefetch`; here timed on the main
thread, apart), the main thread's CPU without them (what bounds a 2-core run), the process's
CPU, wall time and the load average, as sweeps per CPU second and per wall second. With
``--objects``, the mapper's own CPU per sweep (``StaticMapper.add_sweep``, timed in the thread
that runs it: its worker with ``mapping.thread``, the default, where the ``clean`` row is only
the main thread's hand-over) is also printed as median and mean per sweep.

The probes see one process, so the profile runs the detector's clustering and the mapper in it
(:func:`one_process`: ``detection.process`` and ``mapping.process`` off, the mapper in its
thread), as ``rugslam map`` ran them before it moved them to processes of their own.

``--cprofile K`` also prints cProfile's K functions with the most own time (wall clock).
``--blas-threads library`` lets numpy's BLAS start its own threads (rugslam map runs with one,
:mod:`rugslam.threads`): compare the "process CPU" lines.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import functools
import importlib
import io
import os
import pstats
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from rugslam.config import Config, load_config
from rugslam.errors import RugslamError
from rugslam.io.bag_reader import open_bag
from rugslam.pipeline import Pipeline
from rugslam.threads import single_threaded_blas

#: The probe of the mapper's per-sweep call, reported also as median and mean per sweep.
MAPPER = "mapper: removal + map update (its own thread)"

#: (label, "module:attribute.path"): the functions timed. A name that does not resolve (code
#: moved) is reported and skipped, so the tool outlives refactorings. Functions imported by
#: name into another module are probed there (``rugslam.slam.odometry:one_per_voxel``).
PROBES: list[tuple[str, str]] = [
    ("estimate", "rugslam.slam.odometry:Odometry.estimate"),
    ("sweep preparation (reading thread)", "rugslam.slam.odometry:prepare_sweep"),
    ("  source downsample (reading thread)", "rugslam.slam.preparation:one_per_voxel"),
    ("  voxel downsample (keyframes)", "rugslam.slam.odometry:one_per_voxel"),
    ("  predict (IMU)", "rugslam.slam.odometry:Odometry._predict"),
    ("  motion (IMU propagation)", "rugslam.slam.odometry:Odometry._motion"),
    ("  deskew apply", "rugslam.slam.deskew:SweepMotion.apply"),
    ("  register + verify", "rugslam.slam.odometry:Odometry._register"),
    ("    register", "rugslam.slam.registration:register"),
    ("    aligned fraction", "rugslam.slam.verification:aligned_fraction"),
    ("  keyframe cloud", "rugslam.slam.odometry:Odometry._keyframe_cloud"),
    ("  queue state", "rugslam.slam.odometry:Odometry._queue_state"),
    ("graph.update (iSAM2)", "rugslam.slam.graph:LioGraph.update"),
    ("commit", "rugslam.slam.odometry:Odometry.commit"),
    ("  add keyframe", "rugslam.slam.odometry:Odometry._add_keyframe"),
    ("    loop detect", "rugslam.slam.loop_closure:LoopDetector.detect"),
    ("    graph.moved", "rugslam.slam.graph:LioGraph.moved_poses"),
    ("    rebuild local map", "rugslam.slam.odometry:Odometry._rebuild_local_map"),
    ("  update map", "rugslam.slam.odometry:Odometry._update_map"),
    ("    local map add", "rugslam.slam.localmap:LocalMap.add"),
    ("    target build", "rugslam.slam.registration:Target.__init__"),
    ("    voxel target insert", "rugslam.slam.voxel_target:VoxelTarget.insert"),
    ("      verification tree", "rugslam.slam.voxel_target:VoxelTarget.refresh"),
    ("small_gicp.align", "small_gicp:align"),
    ("small_gicp.KdTree", "small_gicp:KdTree"),
    ("small_gicp.estimate_covariances", "small_gicp:estimate_covariances"),
    ("small_gicp.preprocess_points", "small_gicp:preprocess_points"),
    ("detection (lidar alone)", "rugslam.objects.detection.lidar:LidarDetector.detect"),
    ("detection", "rugslam.objects.detection.context:ContextDetector.detect"),
    ("&nbsp;&nbsp;clusters + classes", "rugslam.objects.detection.lidar:LidarDetector.detect_clusters"),
    ("&nbsp;&nbsp;scene memory", "rugslam.objects.detection.context:SceneMemory.evidence"),
    ("tracking", "rugslam.objects.tracking.fusion:FusionTracker.step"),
    ("prediction", "rugslam.objects.prediction.track_futures:TrackFutures.update"),
    ("clean", "rugslam.pipeline:Pipeline._clean"),
    # the mapper's own work, timed in the thread that runs it (its worker with mapping.thread,
    # the default, where the clean row above is only the hand-over)
    (MAPPER, "rugslam.mapping.removal:StaticMapper.add_sweep"),
]


class Probes:
    """Wraps functions in place with a thread-CPU-time accumulator."""

    def __init__(self) -> None:
        self.cpu_s: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.samples: dict[str, list[float]] = defaultdict(list)  # s, per call
        self.missing: list[str] = []
        self._undo: list[tuple[object, str, object]] = []

    def install(self, probes: list[tuple[str, str]]) -> None:
        for label, where in probes:
            owner, name = self._resolve(where)
            if owner is None:
                self.missing.append(f"{label.strip()} ({where})")
                continue
            original = owner.__dict__[name] if isinstance(owner, type) else getattr(owner, name)
            self._undo.append((owner, name, original))
            setattr(owner, name, self._wrap(label, original))

    def remove(self) -> None:
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)
        self._undo.clear()

    @staticmethod
    def _resolve(where: str) -> tuple[object | None, str]:
        module_name, _, path = where.partition(":")
        try:
            owner: object = importlib.import_module(module_name)
        except ImportError:
            return None, ""
        *parents, name = path.split(".")
        for part in parents:
            owner = getattr(owner, part, None)
            if owner is None:
                return None, ""
        present = name in owner.__dict__ if isinstance(owner, type) else hasattr(owner, name)
        return (owner, name) if present else (None, "")

    def _wrap(self, label: str, function):
        cpu, calls, samples = self.cpu_s, self.calls, self.samples[label]

        @functools.wraps(function)
        def timed(*args, **kwargs):
            t0 = time.thread_time()
            try:
                return function(*args, **kwargs)
            finally:
                spent = time.thread_time() - t0
                cpu[label] += spent
                calls[label] += 1
                samples.append(spent)

        return timed


def one_process(cfg: Config) -> Config:
    """``cfg`` with the detector's clustering and the mapper in this process (the clustering in
    the main thread, the mapper in its thread, as rugslam map ran them before
    ``detection.process`` and ``mapping.process``): the probes count this process's threads."""
    return cfg.model_copy(
        update={
            "detection": cfg.detection.model_copy(update={"process": False}),
            "mapping": cfg.mapping.model_copy(update={"process": False}),
        }
    )


def bag_path(path: Path) -> Path:
    """A simulator recording's bag (``RECORDING/bag``) or the path itself."""
    return path / "bag" if (path / "bag").exists() else path


def profile(path: Path, cfg: Config, objects: bool, max_frames: int | None, cprofile: int) -> str:
    probes = Probes()
    probes.install(PROBES)
    profiler = cProfile.Profile() if cprofile else None
    decode_s = 0.0
    sweeps = 0
    try:
        with open_bag(bag_path(path)) as bag:
            pipeline = Pipeline.from_bag(bag, one_process(cfg), objects=objects)
            frames = pipeline.frames(bag)
            wall0, cpu0, main0 = time.perf_counter(), time.process_time(), time.thread_time()
            if profiler is not None:
                profiler.enable()
            while max_frames is None or sweeps < max_frames:
                t0 = time.thread_time()
                frame = next(frames, None)
                decode_s += time.thread_time() - t0
                if frame is None:
                    break
                if objects:
                    pipeline.step(frame)  # every stage, as rugslam map runs them
                else:
                    pipeline.odometry.process(frame)  # the odometry alone, as bench_lio.py times it
                sweeps += 1
            if objects and pipeline.mapping is not None:
                pipeline.mapping.wait()  # the mapper thread's last sweeps, timed in it
            if profiler is not None:
                profiler.disable()
            wall = time.perf_counter() - wall0
            cpu = time.process_time() - cpu0
            main = time.thread_time() - main0
    finally:
        probes.remove()
    if sweeps == 0:
        raise SystemExit(f"error: no sweeps in {path}")
    stages = main - decode_s  # the main thread's CPU outside decoding
    lines = [
        f"{path}: {sweeps} sweeps, {'whole pipeline' if objects else 'odometry alone'}",
        "",
        "| stage | calls | CPU ms/sweep | ms/call | share of stages |",
        "|---|---|---|---|---|",
    ]
    for label, _ in PROBES:
        if label in probes.calls:
            s, n = probes.cpu_s[label], probes.calls[label]
            # the reading thread's work is counted with decoding, not in the stages' total
            share = "in decoding" if "(reading thread)" in label else f"{100 * s / stages:.1f} %"
            if label == MAPPER and pipeline.mapping is not None:
                share = "in its thread"
            lines.append(
                f"| {label.replace(' ', '&nbsp;', len(label) - len(label.lstrip()))} | {n} | "
                f"{1e3 * s / sweeps:.2f} | {1e3 * s / n:.2f} | {share} |"
            )
    load = os.getloadavg()
    if probes.samples[MAPPER]:
        ms = 1e3 * np.array(probes.samples[MAPPER])
        where = "its worker thread" if pipeline.mapping is not None else "inline"
        lines += [
            "",
            f"mapper (removal + map update, {where}), CPU ms per sweep over {len(ms)} sweeps: "
            f"median {np.median(ms):.1f}, mean {ms.mean():.1f}",
        ]
    lines += [
        "",
        f"decoding + sweep preparation (the reading thread's work in rugslam map): "
        f"{1e3 * decode_s / sweeps:.1f} ms/sweep",
        f"stages (main-thread CPU, decoding excluded): {1e3 * stages / sweeps:.1f} ms/sweep "
        f"= {sweeps / stages:.1f} sweeps per CPU s",
        f"process CPU (all threads, decoding included): {1e3 * cpu / sweeps:.1f} ms/sweep",
        f"wall: {sweeps / wall:.1f} sweeps/s (decoding included), load average {load[0]:.1f}",
    ]
    if probes.missing:
        lines.append("not probed (not found): " + ", ".join(probes.missing))
    if profiler is not None:
        out = io.StringIO()
        pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(cprofile)
        lines += ["", out.getvalue()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="a simulator recording (with bag/) or a bag")
    parser.add_argument("--max-frames", type=int, default=None, help="sweeps at most (default: all)")
    parser.add_argument("--objects", action="store_true", help="the whole pipeline, not the odometry alone")
    parser.add_argument("--config", type=Path, default=None, help="a config YAML (default: the defaults)")
    parser.add_argument("--cprofile", type=int, default=0, metavar="K", help="also print cProfile's top K")
    parser.add_argument(
        "--blas-threads",
        choices=("one", "library"),
        default="one",
        help="one BLAS thread, as rugslam map runs (default), or the library's own choice (one per core)",
    )
    args = parser.parse_args(argv)
    if not args.recording.exists():
        print(f"error: {args.recording} does not exist", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args.config)
        limit = single_threaded_blas() if args.blas_threads == "one" else contextlib.nullcontext()
        with limit:
            print(profile(args.recording, cfg, args.objects, args.max_frames, args.cprofile))
    except RugslamError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
