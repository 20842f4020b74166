"""Benchmark: `rugslam map` over a long simulated recording: resident memory and speed against time.

    python tools/bench_long.py [--scenario sim05] [--duration S] [--work DIR] [--interval S]
                               [--beams N --columns N] [--no-camera] [--max-frames N]
    python tools/bench_long.py --recording SIM [--work DIR] [--max-frames N] [--tag T] [--config FILE]

The scenario (one of sim03..sim07) is simulated once with ``--duration`` seconds (its actors'
routes lengthened to fit; the terrain, and so the area the robot can cover, stays the
scenario's) into ``DIR/<scenario>_<S>s[_<beams>x<columns>][_nocam]/`` and kept for the next run.
``--beams`` / ``--columns`` / ``--no-camera`` shrink the recording, not the scenario: at the
scenario's 80 x 1800 lidar and 640 x 480 camera, 30 minutes are ~72 GB of bag (40 MB per
recording second), more than a laptop (or this machine) keeps free; 32 x 1024 without camera
are ~12 GB. ``--recording SIM`` instead maps a recording that exists already (a `rugslam sim`
folder, e.g. one an earlier run of this tool simulated): nothing is simulated, nothing is
written into it. Then `rugslam map` runs on
its bag as a child process (``--max-frames``: its first N sweeps only; ``--config``: a YAML
overlay for it), and every
``--interval`` seconds of wall time the tool records the run's memory (RSS; with the processes
it forked, the detector's and the mapper's, their proportional set sizes summed), its CPU
time (user + system, all threads and those processes, and the main thread's alone: the bag
reader runs in a thread of its own) and the sweeps it has finished (the lines of the streamed
``poses_tum.txt``). Written into ``DIR`` (``<name>`` is the recording's folder name, then
``_<N>f`` with ``--max-frames``, then ``_<tag>`` with ``--tag``):

- ``long_<name>.csv``: ``wall_s, cpu_s, rss_mb, sweeps, sweeps_per_wall_s,
  sweeps_per_cpu_s, main_cpu_s`` per sample (speeds over the interval since the previous sample);
- ``long_<name>.png``: RSS and sweeps/s against the recording time processed;
- ``long_<name>_map/``: the run's own files (its ``timing.csv`` has the per-stage ms).

It prints the peak RSS, the RSS growth over the second half, and the speed of the first and
the last window (5 recording minutes each, or a fifth of the run when it is shorter) in sweeps
per CPU second: the machine is shared, so CPU time, not wall time, is what the code costs.
The issue's goal: a 30-minute recording, RSS below 4 GB and flat, the last 5 minutes within
10 % of the first 5.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

#: Sweeps per second of recording (the simulated lidar's rate).
LIDAR_HZ = 10.0
#: Recording seconds of the windows compared (the issue's 5 minutes).
WINDOW_S = 300.0


@dataclass
class Sample:
    wall_s: float  # since the child started
    cpu_s: float  # the run's user + system CPU time (its forked processes' too)
    rss_mb: float  # the run's memory, MiB (proportional set sizes, its forked processes' too)
    sweeps: int  # sweeps finished (streamed poses)
    main_cpu_s: float = float("nan")  # the child's main thread's user + system CPU time


def recording_name(scenario: str, duration_s: float, lidar: tuple[int, int] | None, camera: bool) -> str:
    """``<scenario>_<S>s[_<beams>x<columns>][_nocam]``: the recording's folder and files' stem."""
    name = f"{scenario}_{duration_s:g}s"
    if lidar is not None:
        name += f"_{lidar[0]}x{lidar[1]}"
    return name if camera else name + "_nocam"


def simulate(scenario: str, duration_s: float, work: Path, lidar: tuple[int, int] | None = None,
             camera: bool = True) -> Path:
    """Simulate ``scenario`` for ``duration_s`` into ``work`` once; returns the recording folder.
    ``lidar`` (beams, columns) replaces the scenario's lidar resolution; ``camera`` False records
    no images."""
    from rugslam.sim.scenario import load_scenario, scenario_yaml

    out = work / recording_name(scenario, duration_s, lidar, camera)
    if (out / "ground_truth" / "lidar_poses_tum.txt").is_file():
        return out
    spec = load_scenario(scenario)
    spec.duration_s = duration_s
    if lidar is not None:
        spec.sensors.lidar.beams, spec.sensors.lidar.columns = lidar
    spec.sensors.camera.enabled = camera
    # an actor walks at most ~1.6 m/s: its route must outlast the recording (the robot follows
    # actor 1); the routes wander inside the same terrain, so the covered area stays bounded
    fast_mps = max(spec.actors.person_speed_mps[1], spec.actors.trolley_speed_mps[1])
    spec.actors.route_length_m = max(spec.actors.route_length_m, 1.5 * fast_mps * duration_s + 100.0)
    work.mkdir(parents=True, exist_ok=True)
    yaml_path = work / f"{out.name}.yaml"
    yaml_path.write_text(scenario_yaml(spec))
    argv = [sys.executable, "-m", "rugslam.cli", "sim", str(yaml_path), "-o", str(out), "-q"]
    subprocess.run(argv, check=True)
    return out


def count_lines(path: Path) -> int:
    """Pose lines (not the ``#`` header) of a streamed TUM file; 0 while it does not exist."""
    try:
        data = path.read_bytes()
    except OSError:
        return 0
    return max(0, data.count(b"\n") - 1)


def main_thread_cpu_s(proc) -> float:
    """s, user + system CPU time of ``proc``'s main thread (whose thread id is the process id
    on Linux); NaN where the platform does not list threads."""
    try:
        return next(t.user_time + t.system_time for t in proc.threads() if t.id == proc.pid)
    except (StopIteration, OSError, AttributeError):
        return float("nan")


def run_usage(proc) -> tuple[float, int]:
    """(CPU s, resident bytes) of the run: its process and those it forked (the detector's and
    the mapper's, ``detection.process`` / ``mapping.process``). Memory is the proportional set
    size summed (pages a fork still shares count once), where the platform gives it."""
    import psutil

    procs = [proc, *proc.children(recursive=True)]
    cpu_s, rss = 0.0, 0
    for p in procs:
        try:
            t = p.cpu_times()
            cpu_s += t.user + t.system
            try:
                rss += p.memory_full_info().pss
            except (AttributeError, psutil.AccessDenied):
                rss += p.memory_info().rss
        except psutil.NoSuchProcess:
            if p is proc:
                raise
    return cpu_s, rss


def record(
    bag: Path, out: Path, interval_s: float, max_frames: int | None = None, config: Path | None = None
) -> tuple[list[Sample], int]:
    """Run `rugslam map` on ``bag`` into ``out`` (its first ``max_frames`` sweeps, or all; with
    the ``config`` overlay), sampling it; returns the samples and its exit code."""
    import psutil

    # no report.html: scoring a long run against its ground truth is not the run's cost
    argv = [sys.executable, "-P", "-m", "rugslam.cli", "map", str(bag), "-o", str(out), "-q", "--no-report"]
    if max_frames is not None:
        argv += ["--max-frames", str(max_frames)]
    if config is not None:
        argv += ["--config", str(config)]
    start = time.monotonic()
    child = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    proc = psutil.Process(child.pid)
    samples: list[Sample] = []
    while child.poll() is None:
        try:
            # the main thread first: the process's CPU, read after it, is then never below it
            # (reading the memory of each process takes a while, and the run goes on meanwhile)
            main_cpu = main_thread_cpu_s(proc)
            cpu_s, rss = run_usage(proc)
        except psutil.Error:  # ended between poll and the read
            break
        sweeps = count_lines(out / "poses_tum.txt")
        samples.append(Sample(time.monotonic() - start, cpu_s, rss / 2**20, sweeps, main_cpu))
        time.sleep(interval_s)
    return samples, child.wait()


def window_speed(samples: list[Sample], first: bool, sweeps: int, main: bool = False) -> float:
    """Sweeps per CPU second over the first (or last) ``sweeps`` sweeps, from the samples
    (``main``: per CPU second of the main thread alone)."""
    done = [s for s in samples if s.sweeps > 0]
    if len(done) < 2:
        return float("nan")
    if first:
        a = done[0]
        b = next((s for s in done if s.sweeps - a.sweeps >= sweeps), done[-1])
    else:
        # the first sample at the final count: what follows (the report, the map files) is no sweep
        b = next(s for s in done if s.sweeps == done[-1].sweeps)
        a = next((s for s in reversed(done) if b.sweeps - s.sweeps >= sweeps), done[0])
    cpu_s = (b.main_cpu_s - a.main_cpu_s) if main else (b.cpu_s - a.cpu_s)
    return (b.sweeps - a.sweeps) / max(cpu_s, 1e-9)


def write_csv(samples: list[Sample], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["wall_s", "cpu_s", "rss_mb", "sweeps", "sweeps_per_wall_s", "sweeps_per_cpu_s",
                    "main_cpu_s"])  # fmt: skip
        prev = None
        for s in samples:
            wall_rate = cpu_rate = float("nan")
            if prev is not None:
                wall_rate = (s.sweeps - prev.sweeps) / max(s.wall_s - prev.wall_s, 1e-9)
                cpu_rate = (s.sweeps - prev.sweeps) / max(s.cpu_s - prev.cpu_s, 1e-9)
            w.writerow([f"{s.wall_s:.1f}", f"{s.cpu_s:.2f}", f"{s.rss_mb:.1f}", s.sweeps,
                        f"{wall_rate:.3f}", f"{cpu_rate:.3f}", f"{s.main_cpu_s:.2f}"])  # fmt: skip
            prev = s


def plot(samples: list[Sample], path: Path, title: str, smooth: int = 6) -> None:
    """RSS and speed (sweeps per CPU second and per wall second, averaged over ``smooth``
    samples) against the recording minutes processed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    minutes = [s.sweeps / LIDAR_HZ / 60 for s in samples]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax1.plot(minutes, [s.rss_mb for s in samples])
    ax1.set_ylabel("RSS (MiB)")
    ax1.set_title(title)
    ax1.grid(True, alpha=0.3)
    cpu_x, cpu_y, wall_y = [], [], []
    for i in range(smooth, len(samples)):
        a, b = samples[i - smooth], samples[i]
        if b.sweeps > a.sweeps:
            cpu_x.append(minutes[i])
            cpu_y.append((b.sweeps - a.sweeps) / max(b.cpu_s - a.cpu_s, 1e-9))
            wall_y.append((b.sweeps - a.sweeps) / max(b.wall_s - a.wall_s, 1e-9))
    ax2.plot(cpu_x, cpu_y, label="sweeps per CPU second")
    ax2.plot(cpu_x, wall_y, label="sweeps per wall second (shared machine)", alpha=0.6)
    ax2.set_xlabel("recording processed (min)")
    ax2.set_ylabel("sweeps/s")
    ax2.grid(True, alpha=0.3)
    ax2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="sim05", help="sim03..sim07 (default sim05)")
    parser.add_argument("--duration", type=float, default=1800.0, help="s of recording (default 1800)")
    parser.add_argument("--work", type=Path, default=Path("out/bench_long"), help="working folder")
    parser.add_argument("--interval", type=float, default=5.0, help="s of wall time between samples")
    parser.add_argument("--beams", type=int, help="lidar beams (default: the scenario's)")
    parser.add_argument("--columns", type=int, help="lidar firings per revolution (default: the scenario's)")
    parser.add_argument("--no-camera", action="store_true", help="record no images")
    parser.add_argument("--recording", type=Path,
                        help="map this existing `rugslam sim` folder instead of simulating one")
    parser.add_argument("--max-frames", type=int, help="map the first N sweeps only")
    parser.add_argument("--tag", help="appended to the output names (e.g. before / after a change)")
    parser.add_argument("--config", type=Path, help="a YAML overlay for `rugslam map`")
    args = parser.parse_args()
    if (args.beams is None) != (args.columns is None):
        parser.error("--beams and --columns go together")
    if args.max_frames is not None and args.max_frames < 2:
        parser.error("--max-frames must be at least 2")
    lidar = None if args.beams is None else (args.beams, args.columns)
    if args.recording is not None:
        recording = args.recording
        if not (recording / "bag").exists():
            parser.error(f"{recording}: no bag/ in it (expected a `rugslam sim` folder)")
        args.work.mkdir(parents=True, exist_ok=True)
    else:
        recording = simulate(args.scenario, args.duration, args.work, lidar, not args.no_camera)
    name = "long_" + recording.name
    name += f"_{args.max_frames}f" if args.max_frames is not None else ""
    name += f"_{args.tag}" if args.tag else ""
    if args.config is not None and not args.config.is_file():
        parser.error(f"{args.config}: no such config file")
    out = args.work / f"{name}_map"
    samples, code = record(recording / "bag", out, args.interval, args.max_frames, args.config)
    if code != 0 or len(samples) < 3:
        print(f"bench_long: rugslam map exited {code} after {len(samples)} samples", file=sys.stderr)
        return 1
    write_csv(samples, args.work / f"{name}.csv")
    plot(samples, args.work / f"{name}.png", f"rugslam map, {recording.name}")
    total = samples[-1].sweeps
    window = int(min(WINDOW_S * LIDAR_HZ, total / 5))
    first, last = window_speed(samples, True, window), window_speed(samples, False, window)
    half = samples[len(samples) // 2]
    peak = max(s.rss_mb for s in samples)
    print(f"{total} sweeps ({total / LIDAR_HZ / 60:.1f} recording min) in {samples[-1].wall_s:.0f} s wall, "
          f"{samples[-1].cpu_s:.0f} s CPU")
    end = samples[-1].rss_mb
    print(f"RSS peak {peak:.0f} MiB; at half time {half.rss_mb:.0f} MiB, at the end {end:.0f} MiB "
          f"(second half {end - half.rss_mb:+.0f} MiB)")
    print(f"speed, sweeps per CPU second: first {window} sweeps {first:.2f}, last {window} sweeps {last:.2f} "
          f"({100 * (last / first - 1):+.1f} %)")
    first_main = window_speed(samples, True, window, main=True)
    last_main = window_speed(samples, False, window, main=True)
    print(f"  per CPU second of the main thread alone: first {first_main:.2f}, last {last_main:.2f} "
          f"({100 * (last_main / first_main - 1):+.1f} %)")
    print(f"curve: {args.work / name}.csv, {args.work / name}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
