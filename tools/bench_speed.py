"""Benchmark: `rugslam map`'s speed, variants side by side, taking turns on the same recordings.

    python tools/bench_speed.py out/paper/sim00_20s out/paper/sim01_20s \\
        --variant this --variant previous:/tmp/w/old --variant process::tools/configs/mapper_process.yaml \\
        [--repeat 2] [--no-objects] [--beside 1]

A variant is ``LABEL[:CHECKOUT[:CONFIG]]``: the rugslam of a checkout (a folder holding the
``rugslam`` package, e.g. a ``git worktree`` of an older commit; empty: this one) with a config
overlay (empty: the defaults). Each recording is mapped by every variant in turn, ``--repeat``
times (turns interleaved, so a change in the machine's load falls on all of them alike), with
``--no-report``. ``--beside N`` keeps N busy loops running meanwhile: another job on the
machine. Printed per run: the sweeps per second of the run's own loop (``summary.json``: sweeps
over ``wall_s``, which leaves out starting and writing) and the CPU seconds per sweep of its
whole process tree (the run and the processes it forked; starting and writing included); and,
from ``summary.json``'s per-stage means, the main thread's stages in ms per sweep (timing.csv's
``total_ms``: what bounds a run where a core is free), its detection stage (collecting the
detection process's clusters, and the scene's memory) and the detection process's CPU ms per
sweep (``clustering_cpu``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rugslam.outputs import STAGES  # timing.csv's total_ms: the main thread's stages

REPO = Path(__file__).resolve().parent.parent


def parse_variant(text: str) -> tuple[str, Path, Path | None]:
    label, _, rest = text.partition(":")
    checkout, _, config = rest.partition(":")
    return label, Path(checkout) if checkout else REPO, Path(config) if config else None


def stage_means(summary: dict) -> tuple[float, float, float]:
    """(main-thread stages, detection stage, clustering CPU) mean ms per sweep of a run's summary."""
    ms = {name: v["mean"] for name, v in summary.get("stage_ms", {}).items()}
    return sum(ms.get(s, 0.0) for s in STAGES), ms.get("detection", 0.0), ms.get("clustering_cpu", 0.0)


def run_once(
    recording: Path, checkout: Path, config: Path | None, objects: bool, out: Path
) -> tuple[float, float, int]:
    """(sweeps/s of the loop, CPU s of the process tree, sweeps) of one `rugslam map` run (its
    summary.json stays in ``out``)."""
    bag = recording / "bag" if (recording / "bag").exists() else recording
    # -P: `python -m` would put the working directory first on sys.path, ahead of PYTHONPATH, so
    # a run started in a checkout would import that checkout's rugslam for every variant
    argv = [sys.executable, "-P", "-m", "rugslam.cli", "map", str(bag), "-o", str(out), "-q", "--no-report"]
    if config is not None:
        argv += ["--config", str(config)]
    if not objects:
        argv.append("--no-objects")
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    summary = json.loads((out / "summary.json").read_text())
    return summary["sweeps"] / summary["wall_s"], cpu, summary["sweeps"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recordings", nargs="+", type=Path)
    parser.add_argument("--variant", action="append", required=True, help="LABEL[:CHECKOUT[:CONFIG]]")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--no-objects", action="store_true", help="odometry and the map alone")
    parser.add_argument("--beside", type=int, default=0, help="busy loops running meanwhile")
    args = parser.parse_args(argv)
    variants = [parse_variant(v) for v in args.variant]
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.beside)]
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for recording in args.recordings:
                for k in range(args.repeat):
                    for label, checkout, config in variants:
                        out = Path(tmp) / f"{recording.name}_{label}_{k}"
                        rate, cpu, sweeps = run_once(recording, checkout, config, not args.no_objects, out)
                        stages = stage_means(json.loads((out / "summary.json").read_text()))
                        rows.append(
                            (
                                recording.name,
                                label,
                                k + 1,
                                rate,
                                1e3 * cpu / sweeps,
                                *stages,
                                os.getloadavg()[0],
                            )
                        )
                        print(  # as it goes: an interrupted benchmark keeps what it measured
                            f"{recording.name} {label} run {k + 1}: {rate:.2f} sweeps/s, "
                            f"{1e3 * cpu / sweeps:.0f} CPU ms/sweep",
                            file=sys.stderr,
                        )
    finally:
        for h in hogs:
            h.kill()
    mode = "odometry and map alone (--no-objects)" if args.no_objects else "whole pipeline"
    print(f"{mode}, {args.beside} busy loop(s) beside, {time.strftime('%Y-%m-%d %H:%M')}\n")
    print(
        "| recording | variant | run | sweeps/s (loop) | process-tree CPU ms/sweep | main-thread stages ms "
        "| of them detection ms | detection process CPU ms | load after |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, label, k, rate, cpu_ms, main_ms, detect_ms, cluster_ms, load in rows:
        print(
            f"| {name} | {label} | {k} | {rate:.2f} | {cpu_ms:.0f} | {main_ms:.1f} | {detect_ms:.1f} "
            f"| {cluster_ms:.1f} | {load:.1f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
